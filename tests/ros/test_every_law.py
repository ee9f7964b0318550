"""Every law, the same experiment in lockstep as offline: `etilc launch --mode lockstep --law L`
against `etilc offline --law L`, J_k to 1e-9, each iteration's validity and reason, the trial's
status and reason. T = 1 s; with joint 1 limited to 30 N m, pdtype and qfiltered clip at k = 1
(seed 5), so the `aborted` path is compared too. The stack runs in one process (`--in-process`,
the same nodes and core): what the law does cannot depend on how the nodes are spread over
processes, and the multi-process lockstep is compared with offline in
tests/ros/test_lockstep_matches_offline.py."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from etilc_ros.cli import main
from etilc_ros.laws import LAW_NAMES
from tests.ros.conftest import REPO, etilc

ITERATIONS = 2
SEED = 5
SHORT_BOUNDED = ("/**:\n  ros__parameters:\n    trial: {period_s: 1.0, t_eps_s: 0.6}\n"
                 "    limits: {effort_nm: [30.0, 12.0]}\n")
CLIPPING = {"pdtype", "qfiltered"}  # measured offline with these settings: both clip joint 1 at k = 1


@pytest.mark.parametrize("law", LAW_NAMES)
def test_lockstep_runs_every_law_as_offline(law: str, tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    overlay = tmp_path / "short.yaml"
    overlay.write_text(SHORT_BOUNDED)
    common = ["--config", "config/paper.yaml", "--config", str(overlay), "--law", law, "--iterations", str(ITERATIONS),
              "--seed", str(SEED)]
    offline_json, launch_json = tmp_path / "offline.json", tmp_path / "launch.json"
    offline_status = main(["offline", *[str(REPO / a) if a.startswith("config/") else a for a in common],
                           "--json", str(offline_json)])
    done = subprocess.run(etilc("launch", *common, "--mode", "lockstep", "--in-process", "--domain-id", str(domain_id),
                                "--json", str(launch_json)), env=ros_env, cwd=REPO, capture_output=True, text=True,
                          timeout=240)
    assert done.returncode == offline_status, done.stdout + done.stderr
    offline, launched = json.loads(offline_json.read_text()), json.loads(launch_json.read_text())
    assert (launched["status"], launched["reason"]) == (offline["status"], offline["reason"])
    assert offline["status"] == ("aborted" if law in CLIPPING else "done"), offline["reason"]
    rows = [(it["k"], it["valid"], it["reason"]) for it in offline["iterations"]]
    assert [(it["k"], it["valid"], it["reason"]) for it in launched["iterations"]] == rows
    assert [it["J"] for it in launched["iterations"]] == pytest.approx([it["J"] for it in offline["iterations"]],
                                                                      rel=0, abs=1e-9)
    if law in CLIPPING:
        assert rows[-1][:2] == (1, False) and "clipped to the effort limits" in rows[-1][2]
        assert offline["reason"].startswith("iteration 1 was invalid (a clip repeats")
    else:
        assert rows == [(k, True, "") for k in range(ITERATIONS)]
