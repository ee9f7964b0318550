"""`etilc sweep`: the cartesian product of `--set` values times the seeds, run vectorized.

    etilc sweep --config FILE... --set KEY=V1,V2,... [--set ...] --seeds A-B --iterations N
                [--law L] --json OUT [--out DIR]

`--set overlay=FILE,none,...` sweeps whole parameter files (applied after the --config files).
Everything is checked before anything runs: each key against the parameter tables, each value
against its key's range (`ParamSpec.validate`), the seed range, the law against the keys it
takes, and every combination as a whole config. Trials that share all but numeric gains and
the seed run as one batch (`etilc_ros.batch`): one numpy pass per sample advances all of them.

Each trial is its `etilc offline` run: the controller's effort and rate limits on every
command, `abort.max_tau_nm`, and the trial manager's rule after each iteration (a clipped
iteration is invalid and ends the trial, as does J_k past `abort.max_j_rad`); a trial that ends
stops there while the others of its batch run on.

JSON: `{"runs": [{"set": {"gains.gamma3": 20.0}, "seed": 5, "law": "etilc", "J": [...],
"max_abs_tau": [...], "s_sq_integral": [...], "theta_norm": [...], "eta_norm": [...],
"clamped": [...], "status": "done", "reason": "", "diverged": false}, ...], ...}`: `J` lists
the iterations that ran to T, as `etilc offline --json` lists its rows (an aborted trial's last
one is its invalid iteration, or the one whose J_k passed the bound; a trial that stopped within
an iteration, diverged or past `abort.max_tau_nm`, ends at the one before); `status` is `done`,
`aborted` or `diverged` with `reason` the text `etilc offline` (and the trial manager) prints.
`--out DIR`: `J.png` (median and range over seeds of J_k per setting, log scale) and
`summary.md` (the same as a table).
"""

from __future__ import annotations

import difflib
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence, TextIO

import numpy as np
import yaml

from etilc_ros.batch import BatchError, BatchExperiment, BatchIterationResult
from etilc_ros.batch.experiment import ABORTED, DIVERGED, RUNNING, STOPPED, batch_signature, check_batchable
from etilc_ros.config import ExperimentConfig, load_config, make_law, read_parameter_file
from etilc_ros.params import CONTROLLER, LAW_KEYS, TABLES, TRIAL, ConfigError, ParamSpec, ParamValue
from etilc_ros.summary import write_summary

MAX_BATCH = 128  # trials per vectorized pass (memory grows with it: ~1 MB per trial)
# keys an offline run never reads (the nodes, the launcher and the ROS transport do)
ONLINE_ONLY = {"command.stamped", "command.topic", "joint_names", "mode", "watchdog_timeout_s", "checkpoint_dir", "replay",
               "timeout_s", "domain_id", "localhost_only"}
ONLINE_PREFIXES = ("reset.",)


class SweepError(ValueError):
    """A sweep that cannot run as asked: a bad key, value, seed range or law."""


# -- parsing and checking -------------------------------------------------------------------
@dataclass(frozen=True)
class SweptKey:
    """One `--set KEY=V1,V2,...`: the key's section and spec, and its validated values."""

    section: str
    spec: ParamSpec
    values: tuple[ParamValue, ...]

    @property
    def name(self) -> str:
        return self.spec.name


def find_key(name: str) -> tuple[str, ParamSpec]:
    """The section and spec of a parameter name (names are unique across the tables)."""
    for section, table in TABLES.items():
        for spec in table:
            if spec.name == name:
                return section, spec
    known = [spec.name for table in TABLES.values() for spec in table]
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]}?" if close else ""
    raise SweepError(f"--set: unknown key {name!r}{hint}")


def split_values(text: str) -> list[str]:
    """`a,b,[1,2]` -> `['a', 'b', '[1,2]']`: commas inside brackets belong to a list value."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


OVERLAY = ParamSpec("overlay", "str", "none", "A parameter file applied after --config (none: no file)")


def parse_overlays(raw: str) -> SweptKey:
    """`overlay=FILE,none,...`: whole parameter files as the values of one swept dimension."""
    values: list[ParamValue] = []
    for item in split_values(raw):
        if not item:
            raise SweepError(f"--set overlay: empty value in {raw!r}")
        if item != "none":
            try:
                read_parameter_file(item)
            except ConfigError as err:
                raise SweepError(f"--set overlay: {err}") from err
        values.append(item)
    return SweptKey("overlay", OVERLAY, tuple(values))


def parse_set(text: str, joints: int) -> SweptKey:
    """`KEY=V1,V2,...`; each value is read as YAML and checked against the key's range. A number
    given for a per-joint list key sets every joint. `overlay=FILE,...` sweeps parameter files."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepError(f"--set {text!r}: expected KEY=V1,V2,...")
    if key in ("seed", "iterations"):
        raise SweepError(f"--set {key}: use --seeds A-B and --iterations N")
    if key == "overlay":
        return parse_overlays(raw)
    section, spec = find_key(key)
    if key in ONLINE_ONLY or key.startswith(ONLINE_PREFIXES):
        raise SweepError(f"--set {key}: an offline run does not read it (it is for the ROS nodes)")
    texts = split_values(raw)
    if not raw.strip() or any(not t for t in texts):
        raise SweepError(f"--set {key}: empty value in {raw!r}")
    values = []
    for item in texts:
        try:
            value = yaml.safe_load(item)
        except yaml.YAMLError as err:
            raise SweepError(f"--set {key}: {item!r} is not a value ({err.__class__.__name__})") from err
        if spec.kind.endswith("[]") and not isinstance(value, list):
            value = [value] * joints
        try:
            values.append(spec.validate(value, f"--set {section}"))
        except ConfigError as err:
            raise SweepError(str(err)) from err
    if len(set(map(repr, values))) != len(values):
        raise SweepError(f"--set {key}: a value is repeated in {raw!r}")
    return SweptKey(section, spec, tuple(values))


def parse_seeds(text: str) -> list[int]:
    """`A-B` (both included) or `A`."""
    first, sep, last = text.strip().partition("-")
    try:
        a = int(first)
        b = int(last) if sep else a
    except ValueError:
        raise SweepError(f"--seeds {text!r}: expected A-B, two integers") from None
    if b < a:
        raise SweepError(f"--seeds {text}: the range is empty ({b} < {a})")
    seed_spec = next(s for s in TABLES[TRIAL] if s.name == "seed")
    for seed in (a, b):
        try:
            seed_spec.validate(seed, "--seeds")
        except ConfigError as err:
            raise SweepError(str(err)) from err
    return list(range(a, b + 1))


def law_takes(law: str, key: SweptKey) -> bool:
    """Whether `law` reads the key (every key outside the controller's law gains is read by all)."""
    if key.section != CONTROLLER or key.name == "law":
        return True  # (an overlay file is read by every law)
    law_specific = set().union(*LAW_KEYS.values())
    return key.name not in law_specific or key.name in LAW_KEYS[law]


@dataclass(frozen=True)
class Setting:
    """One combination of the swept values, e.g. `{"gains.gamma3": 20.0}`."""

    values: tuple[tuple[str, ParamValue], ...]

    def __hash__(self) -> int:  # a per-joint value is a list: hash what it prints as
        return hash(repr(self.values))

    def as_dict(self) -> dict[str, ParamValue]:
        return dict(self.values)

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={_text(v)}" for k, v in self.values) or "(config)"


def _text(value: ParamValue) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_text(v) for v in value) + "]"  # type: ignore[arg-type]
    return f"{value:g}" if isinstance(value, float) else str(value)


@dataclass
class SweepPlan:
    """Every trial of the sweep, checked and configured."""

    config_paths: list[str]
    keys: list[SweptKey]
    seeds: list[int]
    iterations: int
    settings: list[Setting]
    configs: dict[Setting, ExperimentConfig]
    laws: dict[Setting, str]

    @property
    def n_trials(self) -> int:
        return len(self.settings) * len(self.seeds)


def plan_sweep(config_paths: Sequence[str], sets: Sequence[str], seeds: str, iterations: int,
               law: str | None = None) -> SweepPlan:
    """Check every input and build the config of every setting; raise SweepError (or ConfigError)
    naming what is wrong, before anything runs."""
    base = load_config(config_paths)
    joints = len(base.shared.joint_names)
    keys = [parse_set(text, joints) for text in sets]
    names = [k.name for k in keys]
    for name in names:
        if names.count(name) > 1:
            raise SweepError(f"--set {name} is given twice")
    if law is not None and "law" in names:
        raise SweepError("--law and --set law=... both choose the law: give one")
    seed_list = parse_seeds(seeds)
    iteration_spec = next(s for s in TABLES[TRIAL] if s.name == "iterations")
    try:
        n_iterations = int(iteration_spec.validate(iterations, "--iterations"))  # type: ignore[arg-type]
    except ConfigError as err:
        raise SweepError(str(err)) from err
    settings = [Setting(tuple(zip(names, combo))) for combo in itertools.product(*(k.values for k in keys))]
    configs: dict[Setting, ExperimentConfig] = {}
    laws: dict[Setting, str] = {}
    for setting in settings:
        values = setting.as_dict()
        run_law = str(values.get("law", law or base.controller.law))
        overlay = values.get("overlay", "none")
        if "law" not in values and law is None and overlay != "none":
            run_law = load_config([*config_paths, str(overlay)]).controller.law
        for key in keys:
            if not law_takes(run_law, key):
                takes = ", ".join(LAW_KEYS[run_law])
                raise SweepError(f"law {run_law} does not take the swept key {key.name} (it takes {takes})")
        overrides: dict[str, dict[str, object]] = {}
        paths = list(config_paths)
        for key in keys:
            if key.name == "overlay":
                paths += [] if values["overlay"] == "none" else [str(values["overlay"])]
            else:
                overrides.setdefault(key.section, {})[key.name] = values[key.name]
        overrides.setdefault(CONTROLLER, {})["law"] = run_law
        try:
            config = load_config(paths, overrides)
            make_law(config.controller, config.shared)  # the law's own checks (e.g. the Q filter's cut-off)
            check_batchable(config)
        except (ConfigError, BatchError) as err:
            raise SweepError(f"setting {setting.label}: {err}") from err
        configs[setting] = config
        laws[setting] = run_law
    return SweepPlan(list(config_paths), keys, seed_list, n_iterations, settings, configs, laws)


# -- running --------------------------------------------------------------------------------
DONE = "done"  # every iteration ran (`etilc offline --json`'s status)


@dataclass
class Trial:
    setting: Setting
    seed: int
    law: str
    j: list[float] = field(default_factory=list)
    max_abs_tau: list[float] = field(default_factory=list)
    s_sq_integral: list[float] | None = None
    theta_norm: list[float] | None = None
    eta_norm: list[float] | None = None
    clamped: list[int] = field(default_factory=list)
    status: str = DONE  # DONE, or as `etilc offline` ended: ABORTED or DIVERGED (etilc_ros.batch); STOPPED from outside
    reason: str = ""  # ... and why, as `etilc offline` prints it

    @property
    def diverged(self) -> bool:
        return self.status == DIVERGED

    @property
    def ended(self) -> bool:
        return self.status != DONE

    def as_dict(self) -> dict[str, Any]:
        return {"set": self.setting.as_dict(), "seed": self.seed, "law": self.law, "J": self.j,
                "max_abs_tau": self.max_abs_tau, "s_sq_integral": self.s_sq_integral, "theta_norm": self.theta_norm,
                "eta_norm": self.eta_norm, "clamped": self.clamped, "status": self.status, "reason": self.reason,
                "diverged": self.diverged}


def batches(plan: SweepPlan) -> list[list[Trial]]:
    """Trials grouped so that each group runs as one vectorized pass (at most MAX_BATCH trials)."""
    groups: dict[tuple[object, ...], list[Trial]] = {}
    for setting in plan.settings:
        for seed in plan.seeds:
            law = plan.laws[setting]
            groups.setdefault(batch_signature(plan.configs[setting], law), []).append(Trial(setting, seed, law))
    out = []
    for trials in groups.values():
        out += [trials[i:i + MAX_BATCH] for i in range(0, len(trials), MAX_BATCH)]
    return out


class Progress:
    """A progress bar on a terminal (rewritten in place), one line per iteration elsewhere."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30) -> None:
        self.total = max(total, 1)
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.monotonic()
        self.done = 0

    def update(self, done: int, label: str, line: bool = False) -> None:
        self.done = done
        frac = min(done / self.total, 1.0)
        filled = int(round(frac * self.width))
        text = (f"sweep [{'#' * filled}{'.' * (self.width - filled)}] {100 * frac:5.1f}%  {label}  "
                f"{time.monotonic() - self.start:7.1f} s")
        if self.tty:
            self.stream.write("\r" + text)
            self.stream.flush()
        elif line:
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _values(array: np.ndarray | None, i: int) -> float | None:
    return None if array is None else float(array[i])


def record_iteration(trials: Sequence[Trial], result: BatchIterationResult) -> None:
    """Add iteration `result.k` of a batch to its trials (column i is `trials[i]`): the figures of
    the trials that ran it to T, and the status and reason of those that ended."""
    for i, trial in enumerate(trials):
        if result.status[i] != RUNNING and not trial.ended:
            trial.status, trial.reason = result.status[i], result.end_reason[i]
        if not result.counted[i]:
            continue
        trial.j.append(float(result.j[i]))
        trial.max_abs_tau.append(float(result.max_abs_tau[i]))
        trial.clamped.append(int(result.clamped[i]))
        for name, array in (("s_sq_integral", result.s_sq_integral), ("theta_norm", result.theta_norm),
                            ("eta_norm", result.eta_norm)):
            value = _values(array, i)
            if value is not None:
                if getattr(trial, name) is None:
                    setattr(trial, name, [])
                getattr(trial, name).append(value)


#: `on_iteration(experiment, result, trials)`, after each iteration of a batch has been recorded:
#: it may end trials with `experiment.stop(i, reason)` (a tuner's pruner does)
IterationHook = Callable[[BatchExperiment, BatchIterationResult, Sequence[Trial]], None]


def run_batch(experiment: BatchExperiment, trials: Sequence[Trial], iterations: int,
              on_iteration: IterationHook | None = None,
              on_progress: Callable[[int, int], None] | None = None,
              on_end: Callable[[int], None] | None = None) -> None:
    """Run up to `iterations` iterations of one vectorized batch, recording each into `trials`
    (column i is `trials[i]`), and call `on_iteration` after each. `on_progress(k, j)`: sample j
    of iteration k, now and then. The batch stops when none of its trials runs any more
    (`on_end(k)`, k the last iteration run)."""
    for k in range(iterations):
        def report(j: int, total: int, k: int = k) -> None:
            if on_progress is not None:
                on_progress(k, j)

        result = experiment.run_iteration(report)
        record_iteration(trials, result)
        if on_iteration is not None:
            on_iteration(experiment, result, trials)
        for i, trial in enumerate(trials):  # ended from outside by the hook
            if experiment.status[i] == STOPPED and not trial.ended:
                trial.status, trial.reason = STOPPED, experiment.end_reason[i]
        if not experiment.running.any():  # every trial of the batch has ended
            if on_end is not None:
                on_end(k)
            break


def run_sweep(plan: SweepPlan, progress: Progress | None = None) -> list[Trial]:
    """Run every trial of the plan, batch by batch; the trials in the order of the plan."""
    groups = batches(plan)
    done = 0
    for b, trials in enumerate(groups):
        configs = [plan.configs[t.setting] for t in trials]
        n = configs[0].shared.grid.n_samples
        experiment = BatchExperiment(configs, [t.seed for t in trials], trials[0].law)
        label = f"batch {b + 1}/{len(groups)} ({trials[0].law}, {len(trials)} trials)"

        def report(k: int, j: int, done: int = done, n: int = n, label: str = label) -> None:
            if progress is not None:
                progress.update(done + k * n + j, f"{label}  iteration {k + 1}/{plan.iterations}")

        def line(experiment: BatchExperiment, result: BatchIterationResult, trials: Sequence[Trial],
                 done: int = done, n: int = n, label: str = label) -> None:
            if progress is not None:
                progress.update(done + (result.k + 1) * n, f"{label}  iteration {result.k + 1}/{plan.iterations}",
                                line=True)

        def ended(k: int, done: int = done, n: int = n, label: str = label) -> None:
            if progress is not None:
                progress.update(done + plan.iterations * n, f"{label}  every trial ended at iteration {k}", line=True)

        run_batch(experiment, trials, plan.iterations, line, report, ended)
        done += plan.iterations * n
    if progress is not None:
        progress.close()
    order = {(s, seed): i for i, (s, seed) in enumerate(itertools.product(plan.settings, plan.seeds))}
    return sorted((t for group in groups for t in group), key=lambda t: order[(t.setting, t.seed)])


# -- output ---------------------------------------------------------------------------------
@dataclass
class SettingSummary:
    """Median and range of J_k over the seeds of one setting that have it (that ran iteration k
    to T), and how many of them ended before the last iteration."""

    setting: Setting
    law: str
    seeds: int
    aborted: int
    diverged: int
    median: list[float]
    low: list[float]
    high: list[float]
    peak_tau: float  # median over seeds of max over iterations of max |tau|

    @property
    def last(self) -> int:
        return len(self.median) - 1


def summarize(plan: SweepPlan, trials: Sequence[Trial]) -> list[SettingSummary]:
    out = []
    for setting in plan.settings:
        group = [t for t in trials if t.setting == setting]
        reached = [t for t in group if t.j]
        per_k = [[t.j[k] for t in reached if len(t.j) > k] for k in range(max((len(t.j) for t in reached), default=0))]
        peak = float(np.median([max(t.max_abs_tau) for t in reached])) if reached else math.nan
        out.append(SettingSummary(setting, plan.laws[setting], len(group),
                                  sum(t.status == ABORTED for t in group), sum(t.diverged for t in group),
                                  [float(np.median(v)) for v in per_k], [min(v) for v in per_k],
                                  [max(v) for v in per_k], peak))
    return out


def ended_lines(trials: Sequence[Trial]) -> list[str]:
    """One line per trial that ended before its last iteration: status and reason, as `etilc offline`."""
    return [f"- {t.setting.label}, seed {t.seed} ({t.law}): {t.status}, {len(t.j)} iterations with J_k: {t.reason}"
            for t in trials if t.ended]


def sweep_json(plan: SweepPlan, trials: Sequence[Trial], wall_s: float) -> dict[str, Any]:
    return {
        "config": plan.config_paths,
        "iterations": plan.iterations,
        "seeds": plan.seeds,
        "sets": {k.name: list(k.values) for k in plan.keys},
        "vectorized": True,
        "wall_s": wall_s,
        "runs": [t.as_dict() for t in trials],
    }


def markdown_table(plan: SweepPlan, summaries: Sequence[SettingSummary]) -> str:
    n = plan.iterations - 1
    lines = [
        f"Sweep over {', '.join(k.name for k in plan.keys) or 'seeds only'}: seeds {plan.seeds[0]}-{plan.seeds[-1]}, "
        f"{plan.iterations} iterations, config {', '.join(plan.config_paths)}.",
        "J in rad: median over the seeds that ran iteration k to T [least, largest] (an aborted trial's last, "
        "invalid iteration among them, as `etilc offline` lists it); max |tau| in N m: median over seeds of the "
        "largest over the iterations. aborted, diverged: trials that ended before the last iteration (the "
        "reasons below the table).",
        "",
        f"| setting | law | J_0 | J_{n} | least median J_k (k) | J_{n} / J_0 | max abs tau | aborted | diverged |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        ended = f"{s.aborted}/{s.seeds} | {s.diverged}/{s.seeds} |"
        if not s.median:
            lines.append(f"| {s.setting.label} | {s.law} | - | - | - | - | - | {ended}")
            continue
        best = int(np.argmin(s.median))
        last = f"{s.median[-1]:.4g} [{s.low[-1]:.4g}, {s.high[-1]:.4g}]"
        full = len(s.median) == plan.iterations
        lines.append(
            f"| {s.setting.label} | {s.law} | {s.median[0]:.4g} | {last if full else '-'} | "
            f"{s.median[best]:.4g} ({best}) | {f'{s.median[-1] / s.median[0]:.3g}' if full else '-'} | "
            f"{s.peak_tau:.4g} | {ended}")
    return "\n".join(lines) + "\n"


def report_text(plan: SweepPlan, trials: Sequence[Trial]) -> str:
    """The table, then the trials that ended and why."""
    ended = ended_lines(trials)
    return markdown_table(plan, summarize(plan, trials)) + (
        "\nTrials that ended before the last iteration:\n\n" + "\n".join(ended) + "\n" if ended else "")


def j_figure(path: Path, plan: SweepPlan, summaries: Sequence[SettingSummary], title: str | None = None) -> Path:
    """J_k per setting: the median over seeds (line) and its range (band), log scale."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    many = len(summaries) > 4
    fig = Figure(figsize=(7.0, 4.2 + (0.22 * ((len(summaries) + 1) // 2) if many else 0.0)), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for s in summaries:
        if not s.median:
            continue
        k = np.arange(len(s.median))
        (line,) = ax.semilogy(k, s.median, "o-", markersize=3, linewidth=1.2, label=s.setting.label)
        ax.fill_between(k, s.low, s.high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration k")
    ax.set_ylabel("J_k (rad)")
    seeds = f"seeds {plan.seeds[0]}-{plan.seeds[-1]}" if len(plan.seeds) > 1 else f"seed {plan.seeds[0]}"
    ax.set_title(title or f"J_k: median and range over {seeds}")
    ax.grid(True, which="both", alpha=0.3)
    if many:  # below the axes, out of the curves' way
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=7, frameon=False)
    else:
        ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def write_outputs(out_dir: Path, plan: SweepPlan, trials: Sequence[Trial]) -> tuple[Path, Path]:
    summaries = summarize(plan, trials)
    out_dir.mkdir(parents=True, exist_ok=True)
    figure = j_figure(out_dir / "J.png", plan, summaries)
    table = out_dir / "summary.md"
    table.write_text(report_text(plan, trials) + "\n![J_k per setting](J.png)\n", encoding="utf-8")
    return figure, table


# -- command line ---------------------------------------------------------------------------
def cmd_sweep(args: Any, clock: Callable[[], float] = time.monotonic) -> int:
    stdout, stderr = sys.stdout, sys.stderr
    try:
        plan = plan_sweep(args.config, args.set or [], args.seeds, args.iterations, args.law)
    except SweepError as err:
        raise ConfigError(str(err)) from err
    groups = batches(plan)
    motions = "; ".join(dict.fromkeys(config.shared.reference.describe() for config in plan.configs.values()))
    print(f"etilc sweep: {len(plan.settings)} settings x {len(plan.seeds)} seeds = {plan.n_trials} trials, "
          f"{plan.iterations} iterations, {len(groups)} vectorized batch{'es' if len(groups) != 1 else ''}, "
          f"motion {motions}",
          file=stdout, flush=True)
    total = sum(plan.iterations * plan.configs[g[0].setting].shared.grid.n_samples for g in groups)
    start = clock()
    trials = run_sweep(plan, Progress(total, stderr))
    wall = clock() - start
    path = write_summary(args.json, sweep_json(plan, trials, wall))
    print(report_text(plan, trials), file=stdout)
    print(f"wall {wall:.2f} s; json: {path}", file=stdout)
    if args.out:
        figure, table = write_outputs(Path(args.out), plan, trials)
        print(f"figure: {figure}\ntable: {table}", file=stdout)
    return 0


def load_runs(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The runs of a sweep's JSON."""
    return list(json.loads(Path(path).read_text(encoding="utf-8"))["runs"])
