"""`etilc tune`: the search space, a search end to end (overlay reproduced by `etilc offline`),
failed and pruned trials, resuming after SIGINT and SIGKILL, and two processes on one PostgreSQL study."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

import pytest

from etilc_ros.cli import main
from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.tune import (TuneError, objective_value, open_study, parse_param, plan_tune, run_search)

optuna = pytest.importorskip("optuna")

REPO = Path(__file__).resolve().parents[1]
PAPER = str(REPO / "config" / "paper.yaml")
SHORT = "/**:\n  ros__parameters:\n    trial:\n      period_s: 1.0\n"  # T = 1 s: 1000 samples per iteration


@pytest.fixture
def short(tmp_path: Path) -> str:
    path = tmp_path / "short.yaml"
    path.write_text(SHORT, encoding="utf-8")
    return str(path)


def tune_args(short: str, out: Path, *extra: str) -> list[str]:
    return ["tune", "--config", PAPER, "--config", short, "--param", "gains.gamma3=log:1:50",
            "--param", "gains.lambda=2:30", "--seeds", "0-1", "--iterations", "3", "--out", str(out), *extra]


# -- the search space ---------------------------------------------------------------------------
def test_param_forms() -> None:
    log = parse_param("gains.gamma3=log:1:200", 2)
    assert (log.kind, log.low, log.high, log.section) == ("log", 1.0, 200.0, "etilc_controller")
    uniform = parse_param("gains.mu=0.1:0.9", 2)
    assert (uniform.kind, uniform.low, uniform.high) == ("uniform", 0.1, 0.9)
    choice = parse_param("gains.eta_bar=2,30", 2)
    assert choice.kind == "categorical" and choice.choices == (2.0, 30.0)
    law_option = parse_param("rectified.reference_velocity=literal,filtered", 2)
    assert law_option.choices == ("literal", "filtered")
    per_joint = parse_param("feedback.kp=10:100", 2)
    assert per_joint.joints == 2 and per_joint.value_of({"feedback.kp": 50.0}) == [50.0, 50.0]


@pytest.mark.parametrize(("text", "match"), [
    ("gains.gamma3", "expected KEY=log:A:B"),
    ("gains.gama3=1:2", "unknown key 'gains.gama3'; did you mean gains.gamma3"),
    ("gains.gamma3=5:1", "the range 5:1 is empty"),
    ("gains.gamma3=log:0:1", "a log range needs A > 0"),
    ("gains.mu=0.5:1.5", r"gains.mu must be in \(0, 1\)"),
    ("gains.gamma3=-1:5", "gains.gamma3"),
    ("gains.gamma3=a:b", "'a' is not a number"),
    ("gains.gamma3=5", "at least two values"),
    ("seed=0:5", "use --seeds"),
    ("command.topic=a,b", "an offline run does not read it"),
])
def test_bad_params_say_what_is_wrong(text: str, match: str) -> None:
    with pytest.raises(TuneError, match=match):
        parse_param(text, 2)


def test_plan_checks() -> None:
    with pytest.raises(TuneError, match="given twice"):
        plan_tune([PAPER], ["gains.mu=0.1:0.9", "gains.mu=0.2:0.8"], "0-1", 3)
    with pytest.raises(TuneError, match="law ptype does not take the key gains.gamma3"):
        plan_tune([PAPER], ["gains.gamma3=1:5"], "0-1", 3, law="ptype")
    with pytest.raises(TuneError, match="J_mean averages the last 5"):
        plan_tune([PAPER], ["gains.gamma3=1:5"], "0-1", 3, objective="J_mean")
    with pytest.raises(TuneError, match="the range is empty"):
        plan_tune([PAPER], ["gains.gamma3=1:5"], "3-1", 3)
    assert objective_value([[3.0, 2.0, 1.0], [3.0, 2.0, 1.5]], "J_last") == 1.5  # the worst seed
    assert objective_value([[9.0] + [1.0] * 5, [2.0] * 6], "J_mean") == 2.0


# -- a search end to end --------------------------------------------------------------------------
def test_a_search_writes_an_overlay_that_etilc_offline_reproduces(tmp_path: Path, short: str,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "tuned.yaml"
    assert main(tune_args(short, out, "--trials", "4", "--batch", "2", "--sampler-seed", "1",
                          "--report", str(tmp_path / "report"))) == 0
    text = capsys.readouterr().out
    assert "study 'tuned' in sqlite:///" + str(tmp_path / "tuned.db") in text  # the default storage, beside --out
    assert sum(line.startswith("trial ") for line in text.splitlines()) == 4  # one line per trial
    study = optuna.load_study(study_name="tuned", storage="sqlite:///" + str(tmp_path / "tuned.db"))
    best = study.best_trial
    assert f"best: trial {best.number}, J_last {best.value!r}" in text
    overlay = load_config([PAPER, short, str(out)])
    assert overlay.controller.gains.lam == best.params["gains.lambda"]
    assert overlay.controller.gains.gamma3 == best.params["gains.gamma3"]
    j_last = []
    for seed in (0, 1):  # the single offline run of each seed, with the overlay
        rows = OfflineExperiment(overlay, seed=seed).run(3)
        j_last.append(rows[-1].j)
    assert j_last == pytest.approx(best.user_attrs["J_last"], rel=0, abs=1e-9)
    assert best.value == pytest.approx(max(j_last), rel=0, abs=1e-9)
    # and through the command line, as the overlay's header says
    assert main(["offline", "--config", PAPER, "--config", short, "--config", str(out), "--seed", "1",
                 "--iterations", "3"]) == 0
    assert f"J_2 = {j_last[1]:.6f}" in capsys.readouterr().out
    # every trial's intermediate values are the worst seed's J_k, k = 0..2
    for trial in study.trials:
        assert sorted(trial.intermediate_values) == [0, 1, 2]
        assert trial.intermediate_values[2] == pytest.approx(trial.value, rel=0, abs=1e-15)
    report = tmp_path / "report"
    for name in ("history.png", "intermediate.png", "importance.png", "slice.png"):
        assert (report / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (report / "summary.md").read_text(encoding="utf-8")
    assert "Trials: 4 complete, 0 pruned, 0 failed." in summary
    assert f"| {best.number} | {best.value:.4g} |" in summary


def test_an_infeasible_trial_fails_with_its_reason_never_a_crash(tmp_path: Path, short: str,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """|tau| peaks at about 27 N m: with --max-tau-nm 5 every trial aborts; no overlay, exit 1."""
    out = tmp_path / "tuned.yaml"
    assert main(tune_args(short, out, "--trials", "2", "--batch", "2", "--max-tau-nm", "5",
                          "--report", str(tmp_path / "report"))) == 1
    captured = capsys.readouterr()
    assert "failed: seed 0: aborted at iteration 0:" in captured.out
    assert "no trial of the study completed: no overlay written" in captured.err
    assert not out.exists()
    study = optuna.load_study(study_name="tuned", storage="sqlite:///" + str(tmp_path / "tuned.db"))
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.FAIL] * 2
    assert all(t.user_attrs["reason"].startswith("seed 0: aborted at iteration 0: etilc_controller: |tau| = ")
               and t.user_attrs["reason"].endswith("exceeds abort.max_tau_nm = 5") for t in study.trials)
    summary = (tmp_path / "report" / "summary.md").read_text(encoding="utf-8")
    assert "## Failed trials" in summary and "- trial 0: seed 0: aborted at iteration 0:" in summary


def test_a_pruned_trial_stops_its_columns(tmp_path: Path, short: str) -> None:
    """Optuna's ThresholdPruner prunes every trial at its first report: the batch stops after
    iteration 0 and the trials are PRUNED with the iteration named."""
    plan = plan_tune([PAPER, short], ["gains.gamma3=log:1:50"], "0-1", 3)
    storage = "sqlite:///" + str(tmp_path / "t.db")
    study, heartbeat = open_study(storage, "pruned", plan, 0, "none")
    study.pruner = optuna.pruners.ThresholdPruner(upper=1e-9)
    seen = []
    start = time.monotonic()
    outcomes = run_search(study, plan, 2, 2, heartbeat, seen.append)
    assert [o.state for o in outcomes] == ["pruned", "pruned"] and seen == outcomes
    assert all(o.reason.startswith("pruned at iteration 0 (worst seed's J_0 = ") for o in outcomes)
    assert [sorted(t.intermediate_values) for t in study.trials] == [[0], [0]]
    assert all(t.state == optuna.trial.TrialState.PRUNED for t in study.trials)
    assert time.monotonic() - start < 60


def test_a_study_that_measures_something_else_is_refused(tmp_path: Path, short: str) -> None:
    storage = "sqlite:///" + str(tmp_path / "t.db")
    open_study(storage, "s", plan_tune([PAPER, short], ["gains.gamma3=log:1:50"], "0-1", 3), None, "median")
    with pytest.raises(TuneError, match=r"measures something else \(seeds: \[0, 1\] \(this command: \[0, 1, 2\]\)"):
        open_study(storage, "s", plan_tune([PAPER, short], ["gains.gamma3=log:1:50"], "0-2", 3), None, "median")


# -- resuming -------------------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the dropped one, on purpose
def test_an_interrupt_lost_in_a_finalizer_still_ends_the_search() -> None:
    """Python swallows an exception raised while a finalizer runs ("Exception ignored in ..."):
    a SIGINT whose KeyboardInterrupt came then is raised again at the search's next look."""
    from etilc_ros.tune import _Interrupt

    class Finalized:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)  # the handler runs here, inside __del__, and its exception is dropped

    previous = signal.signal(signal.SIGINT, _Interrupt.handle)
    _Interrupt.requested = False
    try:
        Finalized()
        with pytest.raises(KeyboardInterrupt):
            _Interrupt.check()
    finally:
        signal.signal(signal.SIGINT, previous)
        _Interrupt.requested = False


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "etilc_ros.cli", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _trial_lines(process: subprocess.Popen[str], n: int, timeout_s: float) -> list[str]:
    """Read stdout until n trial lines have come."""
    assert process.stdout is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while sum(line.startswith("trial ") for line in lines) < n:
        assert time.monotonic() < deadline, lines
        line = process.stdout.readline()
        assert line, f"the process ended: {lines}"
        lines.append(line)
    return lines


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_a_killed_search_resumes_from_its_finished_trials(tmp_path: Path, short: str, sig: signal.Signals) -> None:
    out = tmp_path / "tuned.yaml"
    storage = "sqlite:///" + str(tmp_path / "tuned.db")
    process = _start(tune_args(short, out, "--trials", "50", "--batch", "1"))
    try:
        _trial_lines(process, 2, 120)
        process.send_signal(sig)
        out_text, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    study = optuna.load_study(study_name="tuned", storage=storage)
    finished = {t.number: t.value for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE}
    assert len(finished) >= 2
    if sig in (signal.SIGINT, signal.SIGTERM):
        assert process.returncode == 130 and "interrupted" in err, (process.returncode, err[-3000:], out_text[-1000:])
        interrupted = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
        assert [t.user_attrs["reason"] for t in interrupted] in ([], ["interrupted"])
        assert not [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
        assert out.exists()  # the best so far
    else:
        assert process.returncode == -signal.SIGKILL
    again = subprocess.run([sys.executable, "-m", "etilc_ros.cli", *tune_args(short, out, "--trials", "2", "--batch", "1")],
                           cwd=REPO, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(finished)} complete" in again.stdout.splitlines()[0]
    study = optuna.load_study(study_name="tuned", storage=storage)
    complete = {t.number: t.value for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE}
    assert {n: complete[n] for n in finished} == finished  # nothing finished was lost ...
    assert len(complete) == len(finished) + 2  # ... and the new trials came after them
    assert min(set(complete) - set(finished)) > max(finished)


# -- several processes on one PostgreSQL study ---------------------------------------------------
def postgres_bindir() -> Path | None:
    """Debian's server binaries: `pg_config --bindir`, else /usr/lib/postgresql/*/bin."""
    candidates = []
    if shutil.which("pg_config"):
        out = subprocess.run(["pg_config", "--bindir"], capture_output=True, text=True, check=False).stdout.strip()
        candidates.append(Path(out))
    candidates += sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True)
    for path in candidates:
        if (path / "initdb").exists() and (path / "pg_ctl").exists():
            return path
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def postgres() -> Iterator[str]:
    """A PostgreSQL server of the test's own: initdb and pg_ctl in a temporary directory, its own
    port on 127.0.0.1, trust authentication; stopped and removed at the end. As root the server
    runs as the `postgres` user (initdb refuses root)."""
    bindir = postgres_bindir()
    if bindir is None:
        reason = "no PostgreSQL server binaries (initdb, pg_ctl: Debian's postgresql package; .ci/run installs it)"
        if os.environ.get("ETILC_REQUIRE_POSTGRES"):
            pytest.fail(reason)
        pytest.skip(reason)
    root = Path(tempfile.mkdtemp(prefix="etilc-pg-"))
    prefix: list[str] = []
    if os.geteuid() == 0:
        import pwd

        user = pwd.getpwnam("postgres")
        os.chown(root, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    data, port = root / "data", _free_port()
    try:
        subprocess.run([*prefix, str(bindir / "initdb"), "-D", str(data), "-U", "etilc", "--auth=trust", "-E", "UTF8"],
                       check=True, capture_output=True, timeout=120)
        options = f"-p {port} -c listen_addresses=127.0.0.1 -c unix_socket_directories={root}"
        subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-o", options, "-l", str(root / "log"),
                        "-w", "-t", "60", "start"], check=True, capture_output=True, timeout=120)
        yield f"postgresql://etilc@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"],
                       capture_output=True, timeout=60, check=False)
        shutil.rmtree(root, ignore_errors=True)


def test_two_processes_share_one_postgresql_study(tmp_path: Path, short: str, postgres: str) -> None:
    processes = [_start(tune_args(short, tmp_path / f"out{i}.yaml", "--trials", str(n), "--batch", "1",
                                  "--storage", postgres, "--study", "shared"))
                 for i, n in enumerate((3, 2))]
    results = [p.communicate(timeout=600) for p in processes]
    for p, (_, stderr) in zip(processes, results):
        assert p.returncode == 0, stderr
    study = optuna.load_study(study_name="shared", storage=postgres.replace("postgresql://", "postgresql+psycopg://"))
    numbers = [t.number for t in study.trials]
    assert sorted(numbers) == list(range(5))  # the sum asked for, no number twice
    workers = [t.user_attrs["worker"] for t in study.trials]
    assert sorted(workers.count(w) for w in set(workers)) == [2, 3]  # both contributed what each was asked
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    spans = {w: (min(t.datetime_start for t in study.trials if t.user_attrs["worker"] == w),
                 max(t.datetime_complete for t in study.trials if t.user_attrs["worker"] == w)) for w in set(workers)}
    (a0, a1), (b0, b1) = spans.values()
    assert a0 < b1 and b0 < a1  # at once, not one after the other


def test_the_shipped_overlay_reproduces_its_search() -> None:
    """config/tuned_optuna.yaml (README "Tuning"): `etilc offline`'s J_19 for seed 0 is the figure
    the search reported in its header, to 1e-9, and below 1e-3."""
    overlay = REPO / "config" / "tuned_optuna.yaml"
    reported = next(line for line in overlay.read_text(encoding="utf-8").splitlines() if line.startswith("# J_19 per seed:"))
    j_19 = [float(v) for v in reported.split(":", 1)[1].split(",")]
    rows = OfflineExperiment(load_config([PAPER, str(overlay)]), seed=0).run(20)
    assert rows[-1].j == pytest.approx(j_19[0], rel=1e-5)  # the header's 6 digits
    assert rows[-1].j == pytest.approx(0.00010487700459577837, rel=0, abs=1e-9)  # the study's value (README)
    assert max(j_19) <= 1e-3


def test_a_search_on_the_panda(tmp_path: Path, short: str) -> None:
    """The 7-joint Panda through the same batch: 2 trials x 2 iterations, the best one's J_1 is
    the single offline run's."""
    panda = str(REPO / "config" / "panda.yaml")
    out = tmp_path / "panda.yaml"
    assert main(["tune", "--config", panda, "--config", short, "--param", "gains.gamma3=log:0.5:5", "--seeds", "0",
                 "--iterations", "2", "--trials", "2", "--batch", "2", "--out", str(out)]) == 0
    study = optuna.load_study(study_name="panda", storage="sqlite:///" + str(tmp_path / "panda.db"))
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    rows = OfflineExperiment(load_config([panda, short, str(out)]), seed=0).run(2)
    assert rows[-1].j == pytest.approx(study.best_value, rel=0, abs=1e-9)
