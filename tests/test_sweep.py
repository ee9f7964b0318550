"""`etilc sweep`: the grid, the JSON, the figure and table, the progress bar, and bad input before anything runs."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from etilc_ros.cli import main
from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment, TrialAborted
from etilc_ros.sweep import (Progress, SweepError, batches, parse_seeds, parse_set, plan_sweep, run_sweep, split_values,
                             summarize)

REPO = Path(__file__).resolve().parents[1]
PAPER = str(REPO / "config" / "paper.yaml")


def test_each_run_is_the_single_offline_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """2 values of gamma3 x seeds 0-1 x 3 iterations: every run's J_k is the `etilc offline` run's to 1e-9."""
    out = tmp_path / "sweep.json"
    assert main(["sweep", "--config", PAPER, "--set", "gains.gamma3=2,20", "--seeds", "0-1", "--iterations", "3",
                 "--json", str(out), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "2 settings x 2 seeds = 4 trials, 3 iterations, 1 vectorized batch" in captured.out
    assert "sweep [" in captured.err and "100.0%" in captured.err  # the progress bar, on stderr
    sweep = json.loads(out.read_text(encoding="utf-8"))
    runs = sweep["runs"]
    assert [(r["set"], r["seed"]) for r in runs] == [({"gains.gamma3": 2.0}, 0), ({"gains.gamma3": 2.0}, 1),
                                                    ({"gains.gamma3": 20.0}, 0), ({"gains.gamma3": 20.0}, 1)]
    assert sweep["vectorized"] is True and sweep["iterations"] == 3 and sweep["seeds"] == [0, 1]
    # one of them through the command line itself
    overlay = tmp_path / "gamma3.yaml"
    overlay.write_text("etilc_controller:\n  ros__parameters:\n    gains: {gamma3: 20.0}\n", encoding="utf-8")
    single_json = tmp_path / "single.json"
    assert main(["offline", "--config", PAPER, "--config", str(overlay), "--seed", "1", "--iterations", "3",
                 "--json", str(single_json)]) == 0
    rows = json.loads(single_json.read_text(encoding="utf-8"))["iterations"]
    assert runs[3]["J"] == pytest.approx([r["J"] for r in rows], rel=0, abs=1e-9)
    assert runs[3]["max_abs_tau"] == pytest.approx([r["max_abs_tau"] for r in rows], rel=1e-9)
    assert runs[3]["s_sq_integral"] == pytest.approx([r["s_sq_integral"] for r in rows], rel=1e-9)
    for run in runs[:3]:
        config = load_config([PAPER], {"etilc_controller": dict(run["set"])})
        single = OfflineExperiment(config, seed=run["seed"]).run(3)
        assert run["J"] == pytest.approx([r.j for r in single], rel=0, abs=1e-9)
        assert run["theta_norm"] == pytest.approx([r.proof.theta_norm for r in single], rel=1e-9)
        assert run["diverged"] is False and run["law"] == "etilc"
    # the gains differ: so do the runs
    assert runs[2]["J"][-1] < 0.5 * runs[0]["J"][-1]
    png = (tmp_path / "out" / "J.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "out" / "summary.md").read_text(encoding="utf-8")
    assert "| gains.gamma3=2 | etilc | 0.07454 |" in table and "| gains.gamma3=20 | etilc |" in table
    assert "0/2 |" in table


def test_a_sweep_over_laws_runs_one_batch_per_law(tmp_path: Path) -> None:
    plan = plan_sweep([PAPER], ["law=ptype,pdtype", "trial.period_s=1,1.5"], "0-2", 1)
    assert len(plan.settings) == 4 and plan.n_trials == 12
    groups = batches(plan)
    assert sorted((g[0].law, len(g)) for g in groups) == [("pdtype", 3), ("pdtype", 3), ("ptype", 3), ("ptype", 3)]
    assert {plan.laws[s] for s in plan.settings} == {"ptype", "pdtype"}


def test_overlay_files_as_a_swept_dimension(tmp_path: Path) -> None:
    """`overlay=none,config/tuned.yaml`: the paper's gains and the tuned ones, one vectorized batch."""
    tuned = str(REPO / "config" / "tuned.yaml")
    plan = plan_sweep([PAPER], [f"overlay=none,{tuned}"], "0", 1)
    assert [s.as_dict() for s in plan.settings] == [{"overlay": "none"}, {"overlay": tuned}]
    assert [plan.configs[s].controller.gains.gamma2 for s in plan.settings] == [2.0, 100.0]
    assert len(batches(plan)) == 1
    with pytest.raises(SweepError, match=r"--set overlay: cannot read config .*missing.yaml"):
        plan_sweep([PAPER], [f"overlay={tmp_path / 'missing.yaml'}"], "0", 1)


def test_values_and_seeds() -> None:
    assert split_values("1, 2,[3,4], [5, 6]") == ["1", "2", "[3,4]", "[5, 6]"]
    key = parse_set("feedback.kp=50,[100,20]", joints=2)
    assert key.section == "etilc_controller" and key.values == ([50.0, 50.0], [100.0, 20.0])  # a number: every joint
    assert parse_set("sampling.mode=literal,implicit", 2).values == ("literal", "implicit")
    assert parse_set("trial.t_eps_s=0.5", 2).section == "/**"
    assert parse_seeds("3-5") == [3, 4, 5] and parse_seeds("7") == [7]


@pytest.mark.parametrize(("argv", "message"), [
    (["--set", "gains.gama3=1,2"], "ERROR: --set: unknown key 'gains.gama3'; did you mean gains.gamma3?"),
    (["--set", "gains.mu=0.5,2"], "ERROR: --set etilc_controller: gains.mu must be in (0, 1), got 2"),
    (["--set", "gains.gamma3=2,-1"], "ERROR: --set etilc_controller: gains.gamma3 must be in (0, inf), got -1"),
    (["--set", "gains.gamma3="], "ERROR: --set gains.gamma3: empty value in ''"),
    (["--set", "gains.gamma3=2,2"], "ERROR: --set gains.gamma3: a value is repeated in '2,2'"),
    (["--seeds", "5-3"], "ERROR: --seeds 5-3: the range is empty (3 < 5)"),
    (["--seeds", "a-b"], "ERROR: --seeds 'a-b': expected A-B, two integers"),
    (["--law", "pdtype", "--set", "gains.gamma3=2,20"],
     "ERROR: law pdtype does not take the swept key gains.gamma3 (it takes feedback.kp, feedback.kd, "
     "pdtype.learning_p, pdtype.learning_d)"),
    (["--set", "law=etilc,qfiltered", "--set", "gains.gamma3=2"], "ERROR: law qfiltered does not take the swept key"),
    (["--set", "mode=lockstep"], "ERROR: --set mode: an offline run does not read it (it is for the ROS nodes)"),
    (["--set", "seed=1,2"], "ERROR: --set seed: use --seeds A-B and --iterations N"),
    (["--set", "trial.t_eps_s=0.5,6"],
     "ERROR: setting trial.t_eps_s=6: /**: trial.t_eps_s must be in (0, trial.period_s=5), got 6"),
    (["--law", "qfiltered", "--set", "qfiltered.cutoff_hz=3,600"],
     "ERROR: setting qfiltered.cutoff_hz=600: etilc_controller: qfiltered.cutoff_hz must be in (0, 500) Hz"),
    # `--iterations 0` is a usage error (exit 64), as for offline and launch: tests/test_cli.py
])
def test_bad_input_is_one_line_before_anything_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                                                    message: str) -> None:
    out = tmp_path / "sweep.json"
    args = {"--seeds": "0-1", "--iterations": "2"}
    rest: list[str] = []
    for i in range(0, len(argv), 2):
        if argv[i] in args:
            args[argv[i]] = argv[i + 1]
        else:
            rest += argv[i:i + 2]
    status = main(["sweep", "--config", PAPER, *rest, "--seeds", args["--seeds"], "--iterations", args["--iterations"],
                   "--json", str(out)])
    captured = capsys.readouterr()
    assert status == 1
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), captured.err
    assert "sweep [" not in captured.err and captured.out == "" and not out.exists()


def test_plan_errors_are_sweep_errors() -> None:
    with pytest.raises(SweepError, match=r"--set gains.gamma3 is given twice"):
        plan_sweep([PAPER], ["gains.gamma3=1", "gains.gamma3=2"], "0", 1)
    with pytest.raises(SweepError, match=r"--law and --set law=\.\.\. both choose the law"):
        plan_sweep([PAPER], ["law=etilc"], "0", 1, law="ptype")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_on_a_terminal_and_elsewhere() -> None:
    terminal, log = _Terminal(), io.StringIO()
    for stream in (terminal, log):
        bar = Progress(200, stream, width=10)
        bar.update(50, "batch 1/1", line=False)
        bar.update(100, "batch 1/1", line=True)
        bar.close()
    text = terminal.getvalue()
    assert text.startswith("\rsweep [##........]  25.0%  batch 1/1") and "\rsweep [#####.....]  50.0%" in text
    assert text.endswith("\n") and text.count("\n") == 1  # rewritten in place, one newline at the end
    assert log.getvalue().startswith("sweep [#####.....]  50.0%  batch 1/1") and log.getvalue().count("\n") == 1


def test_a_clipped_trial_aborts_in_the_sweep_as_in_etilc_offline(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """ptype on the paper's bounded arm clips at k = 6 (joint 2 past 12 N m): the sweep's run lists J_0..J_6
    as `etilc offline` does (the last one invalid), ends `aborted` with offline's reason, and says so."""
    out, single_json = tmp_path / "sweep.json", tmp_path / "single.json"
    assert main(["sweep", "--config", PAPER, "--law", "ptype", "--seeds", "0-1", "--iterations", "12",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert main(["offline", "--config", PAPER, "--law", "ptype", "--iterations", "12", "--json", str(single_json)]) == 3
    capsys.readouterr()
    single = json.loads(single_json.read_text(encoding="utf-8"))
    runs = json.loads(out.read_text(encoding="utf-8"))["runs"]
    rows = single["iterations"]
    assert len(rows) == 7 and [r["valid"] for r in rows] == [True] * 6 + [False]
    assert runs[0]["J"] == pytest.approx([r["J"] for r in rows], rel=0, abs=1e-9)
    assert runs[0]["max_abs_tau"] == pytest.approx([r["max_abs_tau"] for r in rows], rel=1e-9)
    assert runs[0]["clamped"] == [r["clamped"] for r in rows] and runs[0]["clamped"][-1] > 0
    assert (runs[0]["status"], runs[0]["reason"]) == (single["status"], single["reason"])
    assert single["status"] == "aborted"
    assert single["reason"].startswith("iteration 6 was invalid (a clip repeats when the iteration is run again")
    assert runs[0]["diverged"] is False
    rows1, status1, reason1 = [], "done", ""
    try:
        OfflineExperiment(load_config([PAPER], {"etilc_controller": {"law": "ptype"}}), seed=1).run(12, rows1.append)
    except TrialAborted as err:
        status1, reason1 = "aborted", err.reason
    assert runs[1]["J"] == pytest.approx([r.j for r in rows1], rel=0, abs=1e-9)
    assert (runs[1]["status"], runs[1]["reason"]) == (status1, reason1) and status1 == "aborted"
    # printed: the count in the table, then each trial's status and reason
    assert "| (config) | ptype | 1.618 | - |" in printed and "| 2/2 | 0/2 |" in printed
    assert f"- (config), seed 0 (ptype): aborted, 7 iterations with J_k: {single['reason']}\n" in printed
    assert f"- (config), seed 1 (ptype): aborted, {len(rows1)} iterations with J_k: {reason1}\n" in printed


def test_abort_max_j_rad_swept_in_one_batch() -> None:
    """The trial manager's J_k bound is read offline, so it may be swept; its values share a batch,
    and the trial past its bound ends while the other runs on."""
    plan = plan_sweep([PAPER], ["abort.max_j_rad=1,50", "trial.period_s=1.2"], "0", 4, law="ptype")
    assert len(batches(plan)) == 1
    bounded, free = run_sweep(plan)
    assert (bounded.status, bounded.reason, len(bounded.j)) == ("aborted", "J_1 = 1.14462 rad exceeds abort.max_j_rad = 1", 2)
    assert (free.status, free.reason, len(free.j)) == ("done", "", 4)
    assert bounded.j == pytest.approx(free.j[:2], rel=0, abs=1e-12)  # the same trial until the bound stops it
    summary = summarize(plan, [bounded, free])
    assert [(s.aborted, s.diverged, len(s.median)) for s in summary] == [(1, 0, 2), (0, 0, 4)]


def test_a_per_joint_list_is_swept_like_a_number() -> None:
    """`--set pdtype.learning_d=[2,0.4],[4,0.8]` (bench/sweep.py's key for pdtype): two settings,
    each configured with its list, and the sweep's J_k are each single run's."""
    plan = plan_sweep([PAPER], ["pdtype.learning_d=[2,0.4],[4,0.8]"], "0", 1, law="pdtype")
    assert [s.as_dict() for s in plan.settings] == [{"pdtype.learning_d": [2.0, 0.4]},
                                                     {"pdtype.learning_d": [4.0, 0.8]}]
    assert len({hash(s) for s in plan.settings}) == 2 and plan.settings[0] == plan.settings[0]
    assert [list(plan.configs[s].controller.pdtype.learning.kd) for s in plan.settings] == [[2.0, 0.4], [4.0, 0.8]]
