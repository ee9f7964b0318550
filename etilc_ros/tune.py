"""`etilc tune`: a Bayesian search for gains on Optuna, over the vectorized batch.

    etilc tune --config FILE... --param KEY=log:A:B | KEY=A:B | KEY=V1,V2,... [--param ...]
               --seeds A-B --iterations N --trials T [--law L] [--objective J_last|J_mean]
               [--max-tau-nm X] [--storage URL] [--study NAME] [--batch M] [--pruner P]
               [--sampler-seed S] --out OVERLAY.yaml [--report DIR]

Each Optuna trial is one set of gains run over the seeds: one column per seed of a vectorized
batch (`etilc_ros.batch`), each column its `etilc offline` run. `--batch M` Optuna trials run
side by side in one batch (their columns together: one numpy pass per sample advances all of
them). After every iteration the trial reports its worst seed's J_k to Optuna, whose pruner
(`median`, `halving` or `none`) may end it; a pruned trial's columns are held at zero effort
from then on and its batch stops once all its trials have ended. A trial one of whose seeds
ends before the last iteration (diverged, or aborted: a clipped, invalid iteration against the
effort limits, |tau| past `abort.max_tau_nm`, which `--max-tau-nm` sets, or J_k past
`abort.max_j_rad`) is a failed trial, its reason (the text `etilc offline` prints) kept in the
study as the trial's user attribute `reason`; so is a setting the config refuses.

The objective, minimised: J at the last iteration (`J_last`) or the mean of the last five
iterations' J (`J_mean`), of the worst seed.

Storage: an SQLite file beside `--out` by default (`tuned.yaml` -> `tuned.db`), so a search that
was interrupted resumes, with its finished trials, when the command is run again with the same
`--study` (default: the stem of `--out`); `--trials` counts the trials this process adds. With
`--storage postgresql://...` several processes on one study share the work. A study remembers
what it measures (configs, seeds, iterations, objective, law, limit): a command that measures
something else is refused rather than mixed into it.

`--out` gets the best trial's values as a parameter-file overlay (`etilc offline --config C
--config OVERLAY`); `--report DIR` Optuna's history, intermediate-value and parameter-importance
figures and `summary.md` with the best trials and why trials failed.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, TextIO

import numpy as np
import yaml

from etilc_ros.batch import BatchError, BatchExperiment, BatchIterationResult
from etilc_ros.batch.experiment import RUNNING, batch_signature, check_batchable
from etilc_ros.config import ExperimentConfig, _nest, load_config, make_law
from etilc_ros.params import CONTROLLER, LAW_KEYS, SHARED, TABLES, TRIAL, ConfigError, ParamSpec, ParamValue
from etilc_ros.sweep import (ONLINE_ONLY, ONLINE_PREFIXES, Setting, SweepError, SweptKey, Trial, find_key, law_takes,
                             parse_seeds, parse_set, run_batch)

if TYPE_CHECKING:  # optuna is imported when the command runs (etilc --help stays fast)
    import optuna

OBJECTIVES = ("J_last", "J_mean")
MEAN_OF_LAST = 5  # iterations averaged by J_mean
PRUNERS = ("median", "halving", "none")
HEARTBEAT_S = 10  # a running trial's heartbeat in the storage, at most this far apart ...
OPEN_ATTEMPTS = 3  # tries to open a storage
GRACE_S = 120  # ... and a trial without one for this long belongs to a process that died: failed at the next start


WORKER = f"{socket.gethostname()}:{os.getpid()}"  # which process ran a trial (user attribute `worker`)


class TuneError(ValueError):
    """A search that cannot run as asked: a bad --param, seed range, objective, storage or study."""


# -- the search space -----------------------------------------------------------------------------
@dataclass(frozen=True)
class TunedParam:
    """One `--param`: a key of the parameter tables and its range (`log` or `uniform`, low..high)
    or its choices (`categorical`: validated values, named in Optuna by their text)."""

    section: str
    spec: ParamSpec
    kind: str  # "log" | "uniform" | "categorical"
    low: float = math.nan
    high: float = math.nan
    choices: tuple[ParamValue, ...] = ()
    labels: tuple[str, ...] = ()
    joints: int = 0  # a per-joint list key: the sampled number for every joint

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def integer(self) -> bool:
        return self.spec.kind.startswith("int")

    def suggest(self, trial: optuna.trial.Trial) -> ParamValue:
        """The trial's value of this key, as the config takes it."""
        if self.kind == "categorical":
            label = trial.suggest_categorical(self.name, list(self.labels))
            return self.choices[self.labels.index(str(label))]
        if self.integer:
            value: float | int = trial.suggest_int(self.name, int(self.low), int(self.high), log=self.kind == "log")
        else:
            value = trial.suggest_float(self.name, self.low, self.high, log=self.kind == "log")
        return [float(value)] * self.joints if self.joints else value

    def value_of(self, params: dict[str, Any]) -> ParamValue:
        """The config value of a finished trial's Optuna params."""
        raw = params[self.name]
        if self.kind == "categorical":
            return self.choices[self.labels.index(str(raw))]
        value = int(raw) if self.integer else float(raw)
        return [float(value)] * self.joints if self.joints else value


def _number(text: str, key: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise TuneError(f"--param {key}: {text!r} is not a number") from None


def parse_param(text: str, joints: int) -> TunedParam:
    """`KEY=log:A:B` (log-uniform), `KEY=A:B` (uniform) or `KEY=V1,V2,...` (categorical); both
    bounds and every choice are checked against the key's range."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw:
        raise TuneError(f"--param {text!r}: expected KEY=log:A:B, KEY=A:B or KEY=V1,V2,...")
    if key in ("seed", "iterations", "overlay"):
        raise TuneError(f"--param {key}: use --seeds A-B and --iterations N; a tune searches gains, not files")
    try:
        section, spec = find_key(key)
    except SweepError as err:
        raise TuneError(str(err).replace("--set", "--param")) from err
    if key in ONLINE_ONLY or key.startswith(ONLINE_PREFIXES):
        raise TuneError(f"--param {key}: an offline run does not read it (it is for the ROS nodes)")
    parts = raw.split(":")
    if len(parts) in (2, 3) and (len(parts) == 2 or parts[0] == "log"):
        kind = "log" if len(parts) == 3 else "uniform"
        if spec.kind not in ("float", "int", "float[]"):
            raise TuneError(f"--param {key}: a range needs a number key; {key} is {spec.kind} (give its values V1,V2)")
        low, high = (_number(p, key) for p in parts[-2:])
        if not low < high:
            raise TuneError(f"--param {key}: the range {low:g}:{high:g} is empty (A must be below B)")
        if kind == "log" and low <= 0.0:
            raise TuneError(f"--param {key}: a log range needs A > 0, got {low:g}")
        list_key = spec.kind.endswith("[]")
        for bound in (low, high):
            value: object = int(bound) if spec.kind == "int" else bound
            if spec.kind == "int" and bound != int(bound):
                raise TuneError(f"--param {key}: {key} is an integer, got the bound {bound:g}")
            try:
                spec.validate([value] * joints if list_key else value, f"--param {section}")
            except ConfigError as err:
                raise TuneError(str(err)) from err
        return TunedParam(section, spec, kind, low, high, joints=joints if list_key else 0)
    try:
        swept: SweptKey = parse_set(text, joints)
    except SweepError as err:
        raise TuneError(str(err).replace("--set", "--param")) from err
    if len(swept.values) < 2:
        raise TuneError(f"--param {key}: give a range A:B or log:A:B, or at least two values V1,V2")
    labels = tuple(_label(v) for v in swept.values)
    return TunedParam(section, spec, "categorical", choices=swept.values, labels=labels)


def _label(value: ParamValue) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


@dataclass(frozen=True)
class TunePlan:
    """Everything a trial is built from, checked before the search starts."""

    config_paths: tuple[str, ...]
    params: tuple[TunedParam, ...]
    seeds: tuple[int, ...]
    iterations: int
    law: str
    law_given: bool
    objective: str
    max_tau_nm: float | None
    motion: str = ""  # the reference, as `etilc sweep` names it

    def identity(self) -> dict[str, Any]:
        """What the study measures: a resumed or shared study must measure the same."""
        return {"config": list(self.config_paths), "seeds": list(self.seeds), "iterations": self.iterations,
                "law": self.law, "objective": self.objective, "max_tau_nm": self.max_tau_nm,
                "params": {p.name: _space_text(p) for p in self.params}}

    def overrides(self, values: dict[str, ParamValue]) -> dict[str, dict[str, object]]:
        out: dict[str, dict[str, object]] = {CONTROLLER: {"law": self.law}}
        if self.max_tau_nm is not None:
            out[SHARED] = {"abort.max_tau_nm": self.max_tau_nm}
        for param in self.params:
            out.setdefault(param.section, {})[param.name] = values[param.name]
        return out

    def config(self, values: dict[str, ParamValue]) -> ExperimentConfig:
        """The config of one trial; ConfigError or BatchError when the setting is refused."""
        config = load_config(list(self.config_paths), self.overrides(values))
        make_law(config.controller, config.shared)  # the law's own checks
        check_batchable(config)
        return config


def _space_text(param: TunedParam) -> str:
    if param.kind == "categorical":
        return ",".join(param.labels)
    return f"{'log:' if param.kind == 'log' else ''}{param.low:g}:{param.high:g}"


def plan_tune(config_paths: Sequence[str], params: Sequence[str], seeds: str, iterations: int,
              law: str | None = None, objective: str = "J_last", max_tau_nm: float | None = None) -> TunePlan:
    """Check every input before anything runs; TuneError (or ConfigError) names what is wrong."""
    base = load_config(config_paths)
    joints = len(base.shared.joint_names)
    if not params:
        raise TuneError("give at least one --param KEY=RANGE to search")
    parsed = tuple(parse_param(text, joints) for text in params)
    names = [p.name for p in parsed]
    for name in names:
        if names.count(name) > 1:
            raise TuneError(f"--param {name} is given twice")
    if "law" in names and law is not None:
        raise TuneError("--law and --param law=... both choose the law: give one")
    if "law" in names:
        raise TuneError("--param law: a search compares gains of one law; run one tune per law (--law L)")
    if objective not in OBJECTIVES:
        raise TuneError(f"--objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    try:
        seed_list = parse_seeds(seeds)
    except SweepError as err:
        raise TuneError(str(err)) from err
    spec = next(s for s in TABLES[TRIAL] if s.name == "iterations")
    try:
        n = int(spec.validate(iterations, "--iterations"))  # type: ignore[arg-type]
    except ConfigError as err:
        raise TuneError(str(err)) from err
    if objective == "J_mean" and n < MEAN_OF_LAST:
        raise TuneError(f"--objective J_mean averages the last {MEAN_OF_LAST} iterations: --iterations must be at "
                        f"least {MEAN_OF_LAST}, got {n}")
    if max_tau_nm is not None:
        limit = next(s for s in TABLES[SHARED] if s.name == "abort.max_tau_nm")
        try:
            limit.validate(float(max_tau_nm), "--max-tau-nm")
        except ConfigError as err:
            raise TuneError(str(err)) from err
    run_law = law or base.controller.law
    for param in parsed:
        if not law_takes(run_law, SweptKey(param.section, param.spec, ())):
            raise TuneError(f"law {run_law} does not take the key {param.name} (it takes {', '.join(LAW_KEYS[run_law])})")
    plan = TunePlan(tuple(config_paths), parsed, tuple(seed_list), n, run_law, law is not None, objective,
                    None if max_tau_nm is None else float(max_tau_nm), base.shared.reference.describe())
    try:  # the config's own values: does it run at all?
        check_batchable(base)
    except BatchError as err:
        raise TuneError(str(err)) from err
    return plan


# -- one trial's figures ------------------------------------------------------------------------
def objective_value(j_per_seed: Sequence[Sequence[float]], objective: str) -> float:
    """The worst seed's J at the last iteration (`J_last`) or mean of the last five (`J_mean`)."""
    if objective == "J_last":
        return max(float(j[-1]) for j in j_per_seed)
    return max(float(np.mean(j[-MEAN_OF_LAST:])) for j in j_per_seed)


@dataclass
class Outcome:
    """How one Optuna trial ended: its value, or pruned / failed with the reason."""

    number: int
    state: str  # "complete" | "pruned" | "failed"
    value: float | None
    reason: str
    j_last: list[float]
    wall_s: float


class _Running:
    """An Optuna trial inside a batch: its columns (one per seed) and its verdict so far."""

    def __init__(self, trial: optuna.trial.Trial, columns: list[int]) -> None:
        self.trial = trial
        self.columns = columns
        self.state = RUNNING  # or "pruned" / "failed"
        self.reason = ""


class _Interrupt:
    """SIGINT and SIGTERM during a search: KeyboardInterrupt at once, and a flag looked at after
    every batch of samples. Python drops an exception raised while a finalizer runs (printing
    "Exception ignored in ..."), so a signal that comes then would be lost and the search would
    run on to its end with exit status 0, as a killed search once did in CI (the finalizer is the
    one way found to lose it). The flag makes the next look raise it again."""

    requested = False

    @classmethod
    def handle(cls, signum: int, frame: object) -> None:
        cls.requested = True
        raise KeyboardInterrupt

    @classmethod
    def check(cls) -> None:
        if cls.requested:
            raise KeyboardInterrupt


def _heartbeat(storage: Any, runs: Sequence[_Running]) -> None:
    for run in runs:
        if run.state == RUNNING:
            storage.record_heartbeat(run.trial._trial_id)


def run_group(plan: TunePlan, runs: list[_Running], configs: list[ExperimentConfig],
              storage: Any, heartbeat: bool) -> list[Trial]:
    """One vectorized batch of the trials `runs` (configs one per trial), seeds as columns; each
    trial reports its worst seed's J_k after every iteration and is pruned or failed on the way."""
    seeds = list(plan.seeds)
    columns, column_configs = [], []
    for run, config in zip(runs, configs):
        run.columns = list(range(len(columns), len(columns) + len(seeds)))
        for seed in seeds:
            columns.append(Trial(Setting((("trial", run.trial.number),)), seed, plan.law))
            column_configs.append(config)
    experiment = BatchExperiment(column_configs, [t.seed for t in columns], plan.law)
    last_beat = [time.monotonic()]

    def on_progress(k: int, j: int) -> None:
        _Interrupt.check()
        if heartbeat and time.monotonic() - last_beat[0] > HEARTBEAT_S / 2:
            _heartbeat(storage, runs)
            last_beat[0] = time.monotonic()

    def on_iteration(exp: BatchExperiment, result: BatchIterationResult, trials: Sequence[Trial]) -> None:
        for run in runs:
            if run.state != RUNNING:
                continue
            ended = [c for c in run.columns if result.status[c] != RUNNING]
            if ended:
                c = ended[0]
                run.state = "failed"
                run.reason = f"seed {trials[c].seed}: {result.status[c]} at iteration {result.k}: {result.end_reason[c]}"
            else:
                value = max(float(result.j[c]) for c in run.columns)
                run.trial.report(value, result.k)
                if result.k < plan.iterations - 1 and run.trial.should_prune():
                    run.state = "pruned"
                    run.reason = f"pruned at iteration {result.k} (worst seed's J_{result.k} = {value:.4g})"
            if run.state != RUNNING:
                for c in run.columns:
                    exp.stop(c, run.reason)

    run_batch(experiment, columns, plan.iterations, on_iteration, on_progress)
    return columns


# -- the study ------------------------------------------------------------------------------------
def default_storage(out: str) -> str:
    """`sqlite:///` + the file beside `--out`: `tuned.yaml` -> `tuned.db`."""
    return "sqlite:///" + str(Path(out).resolve().with_suffix(".db"))


def engine_url(storage_url: str) -> str:
    """SQLAlchemy's URL of a storage: `postgresql://` goes through psycopg 3 (the pinned driver)."""
    if storage_url.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + storage_url.split("://", 1)[1]
    return storage_url


def open_study(storage_url: str, study_name: str, plan: TunePlan, sampler_seed: int | None, pruner: str,
               ) -> tuple[optuna.Study, bool]:
    """Create the study or load it (resume, or join other processes); refuse one that measures
    something else. Returns the study and whether the storage keeps heartbeats."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)  # heartbeat, constant_liar
    heartbeat = True  # every RDB storage keeps them (run_group beats)
    if storage_url.startswith("sqlite:///"):
        Path(storage_url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    for attempt in range(OPEN_ATTEMPTS):  # processes started together race to create the schema: the loser retries
        try:
            storage = optuna.storages.RDBStorage(engine_url(storage_url), heartbeat_interval=HEARTBEAT_S,
                                                 grace_period=GRACE_S, engine_kwargs={"pool_pre_ping": True})
            break
        except Exception as err:  # noqa: BLE001 - SQLAlchemy's and the driver's errors, named in the message
            if attempt == OPEN_ATTEMPTS - 1:
                raise TuneError(f"--storage {storage_url}: cannot open it ({type(err).__name__}: {err})") from err
            time.sleep(1.0 + attempt)
    sampler = optuna.samplers.TPESampler(seed=sampler_seed, constant_liar=True, multivariate=True)
    pruners: dict[str, Callable[[], optuna.pruners.BasePruner]] = {
        "median": lambda: optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=2),
        "halving": lambda: optuna.pruners.SuccessiveHalvingPruner(min_resource=2, reduction_factor=3),
        "none": optuna.pruners.NopPruner,
    }
    try:
        study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize", sampler=sampler,
                                    pruner=pruners[pruner](), load_if_exists=True)
    except Exception as err:  # noqa: BLE001
        raise TuneError(f"study {study_name!r} in {storage_url}: {type(err).__name__}: {err}") from err
    identity = plan.identity()
    known = study.user_attrs.get("measures")
    if known is None:
        study.set_user_attr("measures", identity)
    elif known != identity:
        diff = ", ".join(f"{k}: {known.get(k)!r} (this command: {identity[k]!r})" for k in identity
                         if known.get(k) != identity[k])
        raise TuneError(f"study {study_name!r} in {storage_url} measures something else ({diff}); "
                        f"give another --study")
    optuna.storages.fail_stale_trials(study)  # trials of a process killed mid-search
    return study, heartbeat


def config_trial(plan: TunePlan) -> dict[str, Any] | None:
    """The Optuna params of the config's own values (the first --config files' gains), or None
    where one of them lies outside its --param range or choices."""
    config = load_config(list(plan.config_paths), {CONTROLLER: {"law": plan.law}})
    params: dict[str, Any] = {}
    for param in plan.params:
        value = config.raw[param.section][param.name]
        if param.joints:
            if len(set(value)) != 1:  # type: ignore[arg-type]
                return None
            value = value[0]  # type: ignore[index]
        if param.kind == "categorical":
            if value not in param.choices:
                return None
            params[param.name] = param.labels[param.choices.index(value)]
        elif param.low <= float(value) <= param.high:  # type: ignore[arg-type]
            params[param.name] = value
        else:
            return None
    return params


def counts(study: optuna.Study) -> dict[str, int]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    return {name: sum(t.state == state for t in trials) for name, state in
            (("complete", TrialState.COMPLETE), ("pruned", TrialState.PRUNED), ("failed", TrialState.FAIL),
             ("running", TrialState.RUNNING))}


def best_trial(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    from optuna.trial import TrialState

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def run_search(study: optuna.Study, plan: TunePlan, n_trials: int, batch: int, heartbeat: bool,
               on_outcome: Callable[[Outcome], None],
               on_wave: Callable[[list[int]], None] | None = None) -> list[Outcome]:
    """Ask, run and tell `n_trials` trials, `batch` at a time in one vectorized pass."""
    from optuna.trial import TrialState

    outcomes: list[Outcome] = []
    storage = study._storage
    while len(outcomes) < n_trials:
        wave_start = time.monotonic()
        asked = []
        try:
            _Interrupt.check()
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Heartbeat of storage")  # ask-and-tell: we beat ourselves
                for _ in range(min(batch, n_trials - len(outcomes))):
                    asked.append(study.ask())
                    asked[-1].set_user_attr("worker", WORKER)
            groups: dict[tuple[object, ...], tuple[list[_Running], list[ExperimentConfig]]] = {}
            waiting: list[_Running] = []
            for trial in asked:
                run = _Running(trial, [])
                waiting.append(run)
                values = {p.name: p.suggest(trial) for p in plan.params}
                try:
                    config = plan.config(values)
                except (ConfigError, BatchError) as err:
                    run.state, run.reason = "failed", f"the config refuses the setting: {err}"
                    continue
                group = groups.setdefault(batch_signature(config, plan.law), ([], []))
                group[0].append(run)
                group[1].append(config)
            if on_wave is not None:
                on_wave([t.number for t in asked])
            columns: dict[int, list[Trial]] = {}
            for runs, configs in groups.values():
                cols = run_group(plan, runs, configs, storage, heartbeat)
                for run in runs:
                    columns[run.trial.number] = [cols[c] for c in run.columns]
        except BaseException:
            for trial in asked:  # interrupted: what ran of this wave is lost, the finished trials are kept
                try:
                    trial.set_user_attr("reason", "interrupted")
                    study.tell(trial, state=TrialState.FAIL)
                except Exception:  # noqa: BLE001, S110 - the storage itself may be what failed
                    pass
            raise
        wall = time.monotonic() - wave_start
        for run in waiting:
            trial = run.trial
            cols = columns.get(trial.number, [])
            j_last = [t.j[-1] for t in cols if t.j]
            trial.set_user_attr("J_last", j_last)
            trial.set_user_attr("max_abs_tau_nm", max((max(t.max_abs_tau) for t in cols if t.max_abs_tau), default=None))
            if run.state == RUNNING and cols and all(len(t.j) == plan.iterations for t in cols):
                value = objective_value([t.j for t in cols], plan.objective)
                study.tell(trial, value)
                outcome = Outcome(trial.number, "complete", value, "", j_last, wall)
            elif run.state == "pruned":
                trial.set_user_attr("reason", run.reason)
                study.tell(trial, state=TrialState.PRUNED)
                outcome = Outcome(trial.number, "pruned", None, run.reason, j_last, wall)
            else:
                reason = run.reason or "no J at the last iteration"
                trial.set_user_attr("reason", reason)
                study.tell(trial, state=TrialState.FAIL)
                outcome = Outcome(trial.number, "failed", None, reason, j_last, wall)
            outcomes.append(outcome)
            on_outcome(outcome)
    return outcomes


# -- outputs --------------------------------------------------------------------------------------
def overlay_values(plan: TunePlan, params: dict[str, Any]) -> dict[str, dict[str, ParamValue]]:
    """The sections and values of the overlay for a trial's Optuna params (the law too, if --law chose it)."""
    out: dict[str, dict[str, ParamValue]] = {}
    if plan.law_given:
        out[CONTROLLER] = {"law": plan.law}
    for param in plan.params:
        out.setdefault(param.section, {})[param.name] = param.value_of(params)
    return out


def write_overlay(path: Path, plan: TunePlan, best: optuna.trial.FrozenTrial, study_name: str, storage_url: str,
                  command: str) -> Path:
    """The best trial's values as a ROS 2 parameter file to put after the --config files."""
    doc = {section: {"ros__parameters": _nest(values)} for section, values in overlay_values(plan, best.params).items()}
    seeds = f"{plan.seeds[0]}-{plan.seeds[-1]}"
    header = [
        f"# Found by `etilc tune`: study {study_name!r} ({storage_url}), trial {best.number}.",
        f"# {command}",
        f"# Objective {plan.objective} (worst of seeds {seeds}, {plan.iterations} iterations): {best.value!r}",
        f"# J_{plan.iterations - 1} per seed: {', '.join(f'{j:.6g}' for j in best.user_attrs.get('J_last', []))}",
        f"# Use after the tuned configs: etilc offline --config {' --config '.join(plan.config_paths)} --config {path}",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)
    path.write_text("\n".join(header) + "\n" + body, encoding="utf-8")
    return path


def summary_markdown(study: optuna.Study, plan: TunePlan, study_name: str, top: int = 10) -> str:
    from optuna.trial import TrialState

    n = counts(study)
    done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: (t.value, t.number))
    names = [p.name for p in plan.params]
    lines = [
        f"# etilc tune: study {study_name}",
        "",
        f"Config {', '.join(plan.config_paths)}, law {plan.law}, seeds {plan.seeds[0]}-{plan.seeds[-1]}, "
        f"{plan.iterations} iterations, objective {plan.objective} (worst seed, minimised)"
        + (f", |tau| <= {plan.max_tau_nm:g} N m" if plan.max_tau_nm is not None else "") + ".",
        "Search space: " + ", ".join(f"{p.name} {_space_text(p)}" for p in plan.params) + ".",
        f"Trials: {n['complete']} complete, {n['pruned']} pruned, {n['failed']} failed"
        + (f", {n['running']} running" if n["running"] else "") + ".",
        "",
        f"## The best {min(top, len(done))} trials",
        "",
        "| trial | value | " + " | ".join(names) + f" | J_{plan.iterations - 1} per seed | max abs tau (N m) |",
        "|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for t in done[:top]:
        values = " | ".join(f"{t.params[name]:.4g}" if isinstance(t.params[name], float) else str(t.params[name])
                            for name in names)
        j_last = ", ".join(f"{j:.3g}" for j in t.user_attrs.get("J_last", []))
        peak = t.user_attrs.get("max_abs_tau_nm")
        lines.append(f"| {t.number} | {t.value:.4g} | {values} | {j_last} | "
                     f"{'-' if peak is None else f'{peak:.3g}'} |")
    failed = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
    if failed:
        lines += ["", "## Failed trials", ""]
        lines += [f"- trial {t.number}: {t.user_attrs.get('reason', '(no reason recorded)')}" for t in failed]
    return "\n".join(lines) + "\n"


def write_report(out_dir: Path, study: optuna.Study, plan: TunePlan, study_name: str) -> list[Path]:
    """Optuna's matplotlib figures of the search and summary.md; a figure Optuna cannot draw yet
    (e.g. importances from one complete trial) is named in summary.md instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna.visualization.matplotlib as vis
    from optuna.exceptions import ExperimentalWarning
    from optuna.importance import PedAnovaImportanceEvaluator

    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    missing: list[str] = []
    figures: list[tuple[str, str, Callable[[], Any]]] = [
        ("history.png", "objective per trial and best so far", lambda: vis.plot_optimization_history(study)),
        ("intermediate.png", "worst seed's J_k per iteration of every trial (the pruner's view)",
         lambda: vis.plot_intermediate_values(study)),
        ("importance.png", "parameter importances (PED-ANOVA)",
         lambda: vis.plot_param_importances(study, evaluator=PedAnovaImportanceEvaluator())),
        ("slice.png", "objective against each parameter", lambda: vis.plot_slice(study)),
    ]
    for name, title, draw in figures:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ExperimentalWarning)
                warnings.simplefilter("ignore", UserWarning)
                result = draw()
            axes = result.flat[0] if isinstance(result, np.ndarray) else result
            fig = axes.get_figure()
            fig.set_size_inches(max(fig.get_size_inches()[0], 7.0), max(fig.get_size_inches()[1], 4.5))
            if name in ("history.png", "intermediate.png"):
                ax = result
                ax.set_yscale("log")
                ax.set_xlabel("trial" if name == "history.png" else "iteration k")
                ax.set_ylabel(f"{plan.objective} of the worst seed (rad)" if name == "history.png"
                              else "worst seed's J_k (rad)")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # the importance figure's axes
                fig.tight_layout()
            fig.savefig(out_dir / name, dpi=100)
            plt.close(fig)
            written.append(out_dir / name)
        except Exception as err:  # noqa: BLE001 - Optuna refuses e.g. importances of fewer than 2 trials
            plt.close("all")
            missing.append(f"- {name} ({title}): not drawn: {type(err).__name__}: {err}")
    text = summary_markdown(study, plan, study_name)
    text += "\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in written)
    if missing:
        text += "\n" + "\n".join(missing) + "\n"
    table = out_dir / "summary.md"
    table.write_text(text, encoding="utf-8")
    return [*written, table]


# -- command line ---------------------------------------------------------------------------------
def outcome_line(outcome: Outcome, best: tuple[float, int] | None, iterations: int) -> str:
    best_text = "-" if best is None else f"{best[0]:.4g} (trial {best[1]})"
    if outcome.state == "complete":
        seeds = ", ".join(f"{j:.3g}" for j in outcome.j_last)
        what = f"value {outcome.value:.4g}  (J_{iterations - 1} per seed {seeds})"
    else:
        what = outcome.reason if outcome.state == "pruned" else f"failed: {outcome.reason}"
    return f"trial {outcome.number:>4}  {what}  best {best_text}  [batch {outcome.wall_s:.1f} s]"


def cmd_tune(args: Any, stdout: TextIO | None = None, clock: Callable[[], float] = time.monotonic) -> int:
    from etilc_ros.exit_status import EXIT_ERROR, EXIT_INTERRUPTED

    out = stdout if stdout is not None else sys.stdout
    try:
        plan = plan_tune(args.config, args.param or [], args.seeds, args.iterations, args.law, args.objective,
                         args.max_tau_nm)
        storage_url = args.storage or default_storage(args.out)
        study_name = args.study or Path(args.out).stem
        study, heartbeat = open_study(storage_url, study_name, plan, args.sampler_seed, args.pruner)
    except TuneError as err:
        raise ConfigError(str(err)) from err
    if args.start_from_config and not study.get_trials(deepcopy=False):
        params = config_trial(plan)
        if params is None:
            raise ConfigError("--start-from-config: the config's own values lie outside the --param ranges")
        study.enqueue_trial(params)  # the first trial: the config's gains, as the search's reference
    before = counts(study)
    first = best_trial(study)
    print(f"etilc tune: study {study_name!r} in {storage_url}: {before['complete']} complete, {before['pruned']} pruned, "
          f"{before['failed']} failed trials so far" + (f" (best {first.value:.4g}, trial {first.number})" if first else "")
          + f"; {args.trials} more, {args.batch} per vectorized batch of {len(plan.seeds)} seeds, {plan.iterations} "
          f"iterations, objective {plan.objective}, pruner {args.pruner}, motion {plan.motion}", file=out, flush=True)
    start = clock()
    best = None if first is None else (float(first.value), first.number)  # type: ignore[arg-type]

    def show(outcome: Outcome) -> None:
        nonlocal best
        if outcome.state == "complete" and (best is None or outcome.value < best[0]):  # type: ignore[operator]
            best = (float(outcome.value), outcome.number)  # type: ignore[arg-type]
        print(outcome_line(outcome, best, plan.iterations), file=out, flush=True)

    status = 0
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    _Interrupt.requested = False
    for sig in previous:  # SIGTERM ends as Ctrl-C does: the trials told
        signal.signal(sig, _Interrupt.handle)
    try:
        outcomes = run_search(study, plan, args.trials, args.batch, heartbeat, show)
        _Interrupt.check()  # one that came during the last trial's finalizers
    except KeyboardInterrupt:
        print("interrupted: the trials of the unfinished batch are marked failed ('interrupted'); the finished ones "
              f"are kept: run the same command (--study {study_name}) to go on", file=sys.stderr)
        outcomes, status = [], EXIT_INTERRUPTED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall = clock() - start
    after = counts(study)
    mine = f"{len(outcomes)} trials in {wall:.1f} s: " + ", ".join(
        f"{sum(o.state == s for o in outcomes)} {s}" for s in ("complete", "pruned", "failed")) if outcomes else ""
    print(f"{mine + '; ' if mine else ''}study: {after['complete']} complete, {after['pruned']} pruned, "
          f"{after['failed']} failed", file=out, flush=True)
    winner = best_trial(study)
    if winner is None:
        print("ERROR: no trial of the study completed: no overlay written (the failed trials' reasons are in the "
              "study; --report DIR lists them)", file=sys.stderr)
        if args.report:
            write_report(Path(args.report), study, plan, study_name)
        return status or EXIT_ERROR
    command = "etilc tune " + " ".join(_quoted(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["tune"] else "etilc tune"
    path = write_overlay(Path(args.out), plan, winner, study_name, storage_url, command)
    print(f"best: trial {winner.number}, {plan.objective} {winner.value!r}; J_{plan.iterations - 1} per seed "
          f"{winner.user_attrs.get('J_last')}; " + ", ".join(f"{k}={v!r}" for k, v in winner.params.items()),
          file=out)
    print(f"overlay: {path}", file=out)
    if args.report:
        files = write_report(Path(args.report), study, plan, study_name)
        print(f"report: {', '.join(str(f) for f in files)}", file=out)
    return status


def _quoted(text: str) -> str:
    return text if all(c.isalnum() or c in "-_./:=,@+" for c in text) else "'" + text.replace("'", "'\\''") + "'"
