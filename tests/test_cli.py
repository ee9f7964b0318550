"""`etilc offline`: the table, the JSON summary and the exit statuses."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from etilc_ros.cli import EXIT_DIVERGED, EXIT_ERROR, EXIT_USAGE, main

REPO = Path(__file__).resolve().parents[1]
PAPER = str(REPO / "config" / "paper.yaml")


def test_offline_writes_the_json_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs" / "offline.json"
    assert main(["offline", "--config", PAPER, "--iterations", "2", "--json", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "etilc offline: law etilc, 2 iterations, seed 0, dt 0.001 s" in stdout
    assert "J_0 = 0.074541" in stdout
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert summary["law"] == "etilc"
    assert summary["config"]["sources"] == [PAPER]
    assert summary["config"]["etilc_controller"]["gains.gamma1"] == 5.0
    assert summary["config"]["etilc_trial_manager"]["iterations"] == 2
    rows = summary["iterations"]
    assert [row["k"] for row in rows] == [0, 1]
    for row in rows:
        assert {"k", "J", "max_abs_tau", "q0", "dq0"} <= set(row)
        assert isinstance(row["J"], float) and 0.0 < row["J"] < 1.0
        assert isinstance(row["max_abs_tau"], float) and 0.0 < row["max_abs_tau"] < 100.0
        assert len(row["q0"]) == 2 and len(row["dq0"]) == 2
    assert rows[0]["J"] == pytest.approx(0.07454147370538328, rel=1e-9)
    assert summary.get("diverged") is False
    assert summary["status"] == "done" and summary["reason"] == ""
    assert [p.name for p in out.parent.iterdir()] == ["offline.json"]  # written atomically


def test_law_and_seed_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ptype.json"
    short = tmp_path / "short.yaml"
    short.write_text("/**:\n  ros__parameters:\n    trial:\n      period_s: 1.0\n", encoding="utf-8")
    assert main(["offline", "--config", PAPER, "--config", str(short), "--law", "ptype", "--seed", "3",
                 "--iterations", "1", "--json", str(out)]) == 0
    assert "law ptype, 1 iterations, seed 3" in capsys.readouterr().out
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert summary["law"] == "ptype" and summary["config"]["etilc_trial_manager"]["seed"] == 3
    assert summary["config"]["sources"] == [PAPER, str(short)]


def test_diverging_run_exits_non_zero_without_nan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    literal = tmp_path / "literal.yaml"
    literal.write_text("etilc_controller:\n  ros__parameters:\n    sampling:\n      mode: literal\n", encoding="utf-8")
    out = tmp_path / "diverged.json"
    status = main(["offline", "--config", PAPER, "--config", str(Path(PAPER).parent / "unbounded.yaml"), "--config",
                   str(literal), "--iterations", "6", "--json", str(out)])
    captured = capsys.readouterr()
    assert status == EXIT_DIVERGED != 0
    assert "ERROR: iteration " in captured.err and " diverged at t = " in captured.err
    assert "stopping after" in captured.err
    text = captured.out + captured.err + out.read_text(encoding="utf-8")
    assert "nan" not in text.lower() and "infinity" not in text.lower()
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert summary["diverged"] is True
    assert summary["status"] == "diverged" and " diverged at t = " in summary["reason"]
    assert 0 < len(summary["iterations"]) < 6


def test_an_unwritable_summary_is_refused_before_the_run(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "--config", PAPER, "--iterations", "1", "--json", "/proc/1/offline.json"]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR: --json /proc/1/offline.json cannot be written: ")
    assert "etilc offline:" not in captured.out  # nothing ran


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("etilc_controller:\n  ros__parameters:\n    gains:\n      mu: 2.0\n",
         "ERROR: etilc_controller: gains.mu must be in (0, 1), got 2.0"),
        ("etilc_controller:\n  ros__parameters:\n    gains: {mu: 0.5\n", "not valid YAML"),
        ("nodes:\n  ros__parameters: {}\n", "unknown section 'nodes'"),
    ],
)
def test_bad_config_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(text, encoding="utf-8")
    assert main(["offline", "--config", PAPER, "--config", str(bad), "--iterations", "1"]) == EXIT_ERROR == 1
    err = capsys.readouterr().err
    assert err.startswith("ERROR: ") and message in err
    assert "Traceback" not in err


def test_missing_config_file_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["offline", "--config", str(tmp_path / "none.yaml")]) == 1
    assert capsys.readouterr().err.startswith("ERROR: cannot read config")


def test_console_script(tmp_path: Path) -> None:
    """The installed `etilc` entry point, as a user runs it."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("etilc_trial_manager:\n  ros__parameters:\n    iterations: 0\n", encoding="utf-8")
    script = Path(sys.executable).with_name("etilc")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "etilc_ros.cli"]
    result = subprocess.run(command + ["offline", "--config", PAPER, "--config", str(bad)],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 1
    assert result.stderr.strip() == "ERROR: etilc_trial_manager: iterations must be in [1, 100000], got 0"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["launch", "--config", PAPER, "--domain-id", "300"],
         "argument --domain-id: must be in [0, 232] (as etilc_launcher.domain_id), got 300"),
        (["launch", "--config", PAPER, "--domain-id", "-1"],
         "argument --domain-id: must be in [0, 232] (as etilc_launcher.domain_id), got -1"),
        (["launch", "--config", PAPER, "--domain-id", "4x"], "argument --domain-id: must be an integer in [0, 232], got '4x'"),
        (["offline", "--config", PAPER, "--no-such-option"], "unrecognized arguments: --no-such-option"),
        (["offline"], "the following arguments are required: --config"),
        (["launch", "--config", PAPER, "--mode", "fast"], "argument --mode: invalid choice: 'fast'"),
    ],
)
def test_usage_errors_have_their_own_exit_status(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                 message: str) -> None:
    """Checked before anything starts (no ROS, no process); not 2, which is "diverged"."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == EXIT_USAGE == 64 != EXIT_DIVERGED
    err = capsys.readouterr().err
    assert err.startswith("usage: etilc ") and message in err and "Traceback" not in err


def test_domain_id_bounds_are_accepted() -> None:
    from etilc_ros.cli import build_parser

    for text in ("0", "232"):
        args = build_parser().parse_args(["launch", "--config", PAPER, "--domain-id", text])
        assert args.domain_id == int(text)


def test_usage_error_exit_status_of_the_console_script(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "etilc_ros.cli", "launch", "--config", PAPER, "--domain-id", "300"],
                            capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.returncode == 64
    assert result.stderr.splitlines()[-1] == ("etilc launch: error: argument --domain-id: must be in [0, 232] "
                                              "(as etilc_launcher.domain_id), got 300")


def test_offline_accepts_the_values_rcl_reads_as_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    odd = tmp_path / "odd.yaml"
    odd.write_text("/**:\n  ros__parameters:\n    trial: {period_s: 1, dt_s: 1e-3}\n    robot: {link_lengths_m: [1, 0.6]}\n",
                   encoding="utf-8")
    out = tmp_path / "odd.json"
    assert main(["offline", "--config", PAPER, "--config", str(odd), "--iterations", "1", "--json", str(out)]) == 0
    config = json.loads(out.read_text(encoding="utf-8"))["config"]["/**"]
    assert config["trial.period_s"] == 1.0 and config["trial.dt_s"] == 0.001 and config["robot.link_lengths_m"] == [1.0, 0.6]
    capsys.readouterr()


# -- usage errors of every command's integer options (exit 64, before anything starts) -------------
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["offline", "--config", PAPER, "--iterations", "0"],
         "argument --iterations: must be in [1, 100000] (as etilc_trial_manager.iterations), got 0"),
        (["offline", "--config", PAPER, "--iterations", "-3"],
         "argument --iterations: must be in [1, 100000] (as etilc_trial_manager.iterations), got -3"),
        (["offline", "--config", PAPER, "--iterations", "2.5"],
         "argument --iterations: must be an integer in [1, 100000], got '2.5'"),
        (["offline", "--config", PAPER, "--seed", "-1"],
         "argument --seed: must be in [0, 2147483647] (as etilc_trial_manager.seed), got -1"),
        (["launch", "--config", PAPER, "--iterations", "0"],
         "argument --iterations: must be in [1, 100000] (as etilc_trial_manager.iterations), got 0"),
        (["sweep", "--config", PAPER, "--seeds", "0-1", "--iterations", "0", "--json", "x.json"],
         "argument --iterations: must be in [1, 100000] (as etilc_trial_manager.iterations), got 0"),
        (["launch", "--config", PAPER, "--rt-priority", "100"],
         "argument --rt-priority: must be in [0, 99] (a SCHED_FIFO priority 1-99, or 0 for normal scheduling), got 100"),
        (["launch", "--config", PAPER, "--rt-priority", "-1"],
         "argument --rt-priority: must be in [0, 99] (a SCHED_FIFO priority 1-99, or 0 for normal scheduling), got -1"),
        (["launch", "--config", PAPER, "--rt-priority", "high"],
         "argument --rt-priority: must be an integer in [0, 99], got 'high'"),
    ],
)
def test_out_of_range_option_values_are_usage_errors(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                     message: str) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("usage: etilc ") and err.strip().splitlines()[-1].endswith(f"error: {message}")


def test_the_ends_of_the_ranges_are_accepted() -> None:
    from etilc_ros.cli import build_parser

    for text in ("0", "1", "99"):  # 0: normal scheduling
        assert build_parser().parse_args(["launch", "--config", PAPER, "--rt-priority", text]).rt_priority == int(text)
    args = build_parser().parse_args(["offline", "--config", PAPER, "--iterations", "1", "--seed", "0"])
    assert (args.iterations, args.seed) == (1, 0)


@pytest.mark.parametrize(("argv", "mode"), [([], None), (["--mode", "auto"], "auto"), (["--mode", "realtime"], "realtime"),
                                            (["--mode", "lockstep"], "lockstep")])
def test_the_mode_choice(argv: list[str], mode: str | None) -> None:
    from etilc_ros.cli import build_parser
    from etilc_ros.launch import LaunchOptions, requested_mode

    args = build_parser().parse_args(["launch", "--config", PAPER, *argv])
    assert args.mode == mode
    options = LaunchOptions(config_paths=[PAPER], mode=args.mode)
    # no --mode: auto where the config says realtime (config/paper.yaml, make run), lockstep stays lockstep
    assert requested_mode(options, "realtime") == (mode or "auto")
    assert requested_mode(options, "lockstep") == (mode or "lockstep")


def test_make_run_lets_the_launcher_choose() -> None:
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    line = next(line for line in makefile.splitlines() if "etilc launch" in line)
    assert "--mode" not in line  # auto: realtime where the machine holds 1 kHz, else lockstep


# -- a launch that cannot start still writes its summary (status failed, the reason) ----------------
@pytest.fixture
def launch_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """`etilc launch` called in this process: its ROS environment and lock directory restored after."""
    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS"):
        monkeypatch.setenv(name, "")
    locks = tmp_path / "locks"
    monkeypatch.setenv("ETILC_LOCK_DIR", str(locks))
    return locks


def _failed(capsys: pytest.CaptureFixture[str], summary_path: Path, argv: list[str]) -> tuple[dict, str]:
    assert main(["launch", "--config", PAPER, "--iterations", "1", "--json", str(summary_path), *argv]) == EXIT_ERROR
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR: "), captured.err
    assert "etilc launch: law" not in captured.out  # nothing started
    assert f"summary: {summary_path}" in captured.out
    data = json.loads(summary_path.read_text(encoding="utf-8"))
    assert data["status"] == "failed" and data["aborted"] is False and data["iterations"] == []
    assert data["reason"] == lines[0].removeprefix("ERROR: ")
    return data, lines[0]


def test_an_occupied_domain_writes_a_failed_summary(tmp_path: Path, launch_env: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from etilc_ros import stack_lock

    other, held = stack_lock.claim(177, ["etilc_sim", "etilc_controller", "etilc_trial_manager", "etilc_launcher"],
                                   exclusive_domain=True)
    assert held == {}
    try:
        data, line = _failed(capsys, tmp_path / "s.json", ["--domain-id", "177", "--mode", "lockstep"])
    finally:
        other.release()
    assert line.startswith("ERROR: ROS_DOMAIN_ID=177 already has an etilc stack (etilc_controller, ")
    assert data["law"] == "etilc" and data["config"]["sources"] == [PAPER]
    assert data["mode"] == "lockstep" and data["mode_requested"] == "lockstep" and data["floor"] is None


def test_a_bad_checkpoint_writes_a_failed_summary(tmp_path: Path, launch_env: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    checkpoints = tmp_path / "ck"
    checkpoints.mkdir()
    (checkpoints / "etilc_memory.npz").write_bytes(b"not a checkpoint")
    data, line = _failed(capsys, tmp_path / "s.json", ["--checkpoint-dir", str(checkpoints), "--domain-id", "178"])
    assert line.startswith(f"ERROR: {checkpoints / 'etilc_memory.npz'} is not a checkpoint of law etilc")
    assert data["mode_requested"] == "auto" and data["floor"] is None  # nothing was measured
    assert data["checkpoint_dir"] == str(checkpoints)


def test_a_configuration_error_writes_a_failed_summary(tmp_path: Path, launch_env: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    trigger = tmp_path / "trigger.yaml"
    trigger.write_text("/**:\n  ros__parameters:\n    arm: {driver: external, reset: trigger}\n", encoding="utf-8")
    data, line = _failed(capsys, tmp_path / "s.json", ["--config", str(trigger)])
    assert line == "ERROR: /**: arm.reset: trigger needs arm.reset_service, the std_srvs/Trigger that homes the arm"
    assert data["law"] is None and data["config"] == {"sources": [PAPER, str(trigger)]}  # no valid config to show


@pytest.mark.parametrize("existing", ["bag", "directory", "file"])
def test_record_into_an_existing_path_is_refused_before_any_node(
    tmp_path: Path, launch_env: Path, capsys: pytest.CaptureFixture[str], existing: str
) -> None:
    target = tmp_path / "runs" / "bag"
    if existing == "file":
        target.parent.mkdir()
        target.write_text("x")
    else:
        target.mkdir(parents=True)
        if existing == "bag":
            (target / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    data, line = _failed(capsys, tmp_path / "s.json", ["--record", str(target), "--mode", "lockstep"])
    kind = "a bag" if existing == "bag" else f"a {existing}"
    assert line == (f"ERROR: --record {target} exists already ({kind}): the recorder writes a new bag, give a path that "
                    f"does not exist")
    assert not launch_env.exists()  # refused before the domain was even claimed


def test_record_under_an_unwritable_directory_is_refused(tmp_path: Path, launch_env: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    _, line = _failed(capsys, tmp_path / "s.json", ["--record", "/proc/1/etilc/bag", "--mode", "lockstep"])
    assert line == "ERROR: --record /proc/1/etilc/bag cannot be created: /proc/1 is not a writable directory"


def test_the_readme_states_the_exit_statuses() -> None:
    readme = " ".join((REPO / "README.md").read_text(encoding="utf-8").split())
    assert ("3 aborted (a bound passed, or a clipped iteration; launch also: a node stopped answering: "
            "`status: aborted`") in readme
    assert "64 usage error" in readme and "--iterations 0" in readme and "--rt-priority 100" in readme
