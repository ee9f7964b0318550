"""The running stack, seen from another process through the ROS graph API, is the contract."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from etilc_msgs_py import names
from etilc_ros.params import CONTROLLER_PARAMS, SHARED_PARAMS, SIM_PARAMS, TRIAL_PARAMS
from tests.ros.conftest import REPO, Procs, etilc

PARAMETER_TYPES = {"bool": 1, "int": 2, "float": 3, "str": 4, "float[]": 8, "str[]": 9}


def test_graph_matches_contract(procs: Procs, ros_env: dict[str, str], domain_id: int) -> None:
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep",
                               "--iterations", "50", "--domain-id", str(domain_id)))
    probe = subprocess.run([sys.executable, str(REPO / "tests" / "ros" / "graph_probe.py")], env=ros_env,
                           cwd=REPO, capture_output=True, text=True, timeout=120)
    assert probe.returncode == 0, probe.stdout + probe.stderr
    graph = json.loads(probe.stdout.strip().splitlines()[-1])

    for node in (names.SIM_NODE, names.CONTROLLER_NODE, names.TRIAL_MANAGER_NODE):
        assert node in graph["nodes"]
    for endpoint in (*names.TOPICS, *names.LOCKSTEP_TOPICS):
        assert graph["topics"].get(endpoint.name) == [endpoint.type_name], endpoint.name
    for endpoint in names.SERVICES:
        assert graph["services"].get(endpoint.name) == [endpoint.type_name], endpoint.name

    tables = {
        names.SIM_NODE: SHARED_PARAMS + SIM_PARAMS,
        names.CONTROLLER_NODE: SHARED_PARAMS + CONTROLLER_PARAMS,
        names.TRIAL_MANAGER_NODE: SHARED_PARAMS + TRIAL_PARAMS,
    }
    for node, table in tables.items():
        declared = graph["parameters"][node]
        for spec in table:
            d = declared[spec.name]
            assert d["type"] == PARAMETER_TYPES[spec.kind], spec.name
            assert d["description"] == spec.description
            assert d["read_only"] == spec.read_only
            assert d["constraints"] == f"allowed: {spec.range_text()}"
        assert declared["gains.mu"]["float_range"] if node == names.CONTROLLER_NODE else True
    mu = graph["parameters"][names.CONTROLLER_NODE]["gains.mu"]["float_range"]
    assert mu == [[0.0, 1.0]]
    assert graph["parameters"][names.TRIAL_MANAGER_NODE]["iterations"]["int_range"] == [[1, 100000]]

    # Ctrl-C ends the launcher and every process it started.
    assert stack.poll() is None
    children = subprocess.run(["pgrep", "-P", str(stack.pid)], capture_output=True, text=True).stdout.split()
    assert len(children) == 3  # simulator, controller, trial manager
    stack.send_signal(signal.SIGINT)
    stack.wait(timeout=30)
    assert stack.returncode == 130
    time.sleep(0.5)
    assert [pid for pid in children if Path(f"/proc/{pid}").exists()] == []
