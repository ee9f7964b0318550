"""The stock CLI sees every parameter: `ros2 param dump` of each node prints its whole table.

ros2cli reads a node's parameters with one GetParameters request naming all of them; rclpy
answers nothing for the whole request if one of them has no value (declared by type only), so
every declared parameter must have one: an explicit `auto` or `[]` where it is left to something
else (etilc_ros/params.py).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys

from etilc_ros.config import load_config
from etilc_ros.params import CONTROLLER, SHARED, SIM, TABLES, TRIAL
from tests.ros.conftest import REPO, Procs, etilc

PARAMETER_TYPES = {"bool": 1, "int": 2, "float": 3, "str": 4, "float[]": 8, "str[]": 9}
NOT_SET = 0
KINDS = {spec.name: spec.kind for table in TABLES.values() for spec in table}


def test_every_parameter_of_every_node_is_dumped_with_its_configured_value(
    procs: Procs, ros_env: dict[str, str], domain_id: int
) -> None:
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", "50",
                               "--domain-id", str(domain_id)))
    nodes = {"etilc_sim": SIM, "etilc_controller": CONTROLLER, "etilc_trial_manager": TRIAL}
    probe = subprocess.run([sys.executable, str(REPO / "tests" / "ros" / "param_dump.py"), *nodes], env=ros_env,
                           cwd=REPO, capture_output=True, text=True, timeout=150)
    assert probe.returncode == 0, probe.stdout + probe.stderr
    dumped = json.loads(probe.stdout.strip().splitlines()[-1])

    config = load_config([REPO / "config" / "paper.yaml"], {SIM: {"mode": "lockstep"}, TRIAL: {"iterations": 50}})
    for node, section in nodes.items():
        names, values = dumped[node]["names"], dumped[node]["values"]
        expected = {**config.raw[SHARED], **config.raw[section]}
        assert set(expected) <= set(names), sorted(set(expected) - set(names))
        assert len(values) == len(names)  # the whole table in one answer
        assert [name for name, (kind, _) in values.items() if kind == NOT_SET] == []
        for name, value in expected.items():
            assert values[name][0] == PARAMETER_TYPES[KINDS[name]], name
            if name == "checkpoint_dir":  # the launcher's: the run's log directory
                assert values[name][1].endswith("checkpoints"), values[name]
            else:
                assert values[name][1] == value, name
        # what is left to something else is a value too, of its declared type
        assert values["command.reliable"] == [PARAMETER_TYPES["str"], "auto"]
        assert values["limits.effort_nm"] == [PARAMETER_TYPES["float[]"], []]
        assert values["arm.home_q_rad"] == [PARAMETER_TYPES["float[]"], []]
        assert values["use_sim_time"][0] == PARAMETER_TYPES["bool"]

    stack.send_signal(signal.SIGINT)
    stack.wait(timeout=30)
    assert stack.returncode == 130

