"""Two hosts: the arm's side (`--nodes sim`) and the learning side (`--nodes controller,trial_manager`)
in two network namespaces joined by a veth pair, over DDS with subnet discovery, as the README's
two-host recipe says; the network's faults (lost packets, a cut link) injected with nftables and
`ip link`."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from tests.ros.faults import read_until
from tests.ros.conftest import REPO, Procs
from tests.ros.netns import TwoHosts, missing_tools, unavailable


@pytest.fixture(autouse=True)
def _two_hosts_available() -> None:
    if missing_tools():
        unavailable(missing_tools())

SUBNET = "etilc_launcher:\n  ros__parameters:\n    discovery: subnet\n"
PATIENT = "/**:\n  ros__parameters:\n    trial: {max_retries: 10}\n"
# Realtime with loss shows lost states counted and learning going on; on a saturated machine the
# scheduler's own stalls (runs of hundreds of late samples) would make every iteration invalid, and
# that rule has its own tests (test_safety.py): here a stall is counted, not re-run.
LOSSY_REALTIME = "/**:\n  ros__parameters:\n    trial: {max_retries: 10, max_bad_samples: 100000}\n"


@pytest.fixture
def hosts() -> Iterator[TwoHosts]:
    two = TwoHosts()
    try:
        yield two
    finally:
        two.close()


# Both namespaces share /dev/shm: keep Fast DDS on UDP so that everything crosses the veth.
UDP_ONLY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


@pytest.fixture
def net_env(ros_env: dict[str, str], procs: Procs) -> dict[str, str]:
    procs.env = {**procs.env, **UDP_ONLY}
    return {**ros_env, **UDP_ONLY}


def configs(tmp_path: Path, extra: str = "") -> list[str]:
    path = tmp_path / "two_hosts.yaml"
    path.write_text(SUBNET + extra)
    return ["--config", "config/paper.yaml", "--config", str(path)]


def start_arm_side(procs: Procs, hosts: TwoHosts, cfg: list[str], domain_id: int, mode: str) -> subprocess.Popen[str]:
    return procs.start(*hosts.python(hosts.arm, "-m", "etilc_ros.cli", "launch", *cfg, "--mode", mode, "--nodes", "sim",
                                     "--domain-id", str(domain_id)))


def run_learning_side(hosts: TwoHosts, cfg: list[str], domain_id: int, mode: str, iterations: int, summary: Path,
                      env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    argv = hosts.python(hosts.learner, "-m", "etilc_ros.cli", "launch", *cfg, "--mode", mode, "--nodes",
                        "controller,trial_manager", "--iterations", str(iterations), "--seed", "5", "--domain-id",
                        str(domain_id), "--json", str(summary))
    return subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("loss", [0, 1], ids=["clean", "1%-loss"])
def test_lockstep_across_two_hosts_equals_offline(
    hosts: TwoHosts, procs: Procs, net_env: dict[str, str], tmp_path: Path, domain_id: int, loss: int
) -> None:
    if loss and subprocess.run(["which", "nft"], capture_output=True).returncode != 0:
        unavailable("nft (nftables) is not installed")
    cfg = configs(tmp_path)
    if loss:
        hosts.drop(loss)
    arm = start_arm_side(procs, hosts, cfg, domain_id, "lockstep")
    summary = tmp_path / "summary.json"
    done = run_learning_side(hosts, cfg, domain_id, "lockstep", 2, summary, net_env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert arm.poll() is None  # the arm's side serves until it is stopped
    offline = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=5)
    want = [offline.run_iteration().j for _ in range(2)]
    got = [it["J"] for it in json.loads(summary.read_text())["iterations"]]
    assert got == pytest.approx(want, rel=0, abs=1e-9)


def test_realtime_across_two_hosts_with_loss_completes(
    hosts: TwoHosts, procs: Procs, net_env: dict[str, str], tmp_path: Path, domain_id: int
) -> None:
    if subprocess.run(["which", "nft"], capture_output=True).returncode != 0:
        unavailable("nft (nftables) is not installed")
    cfg = configs(tmp_path, LOSSY_REALTIME)
    hosts.drop(1)
    start_arm_side(procs, hosts, cfg, domain_id, "realtime")
    summary = tmp_path / "summary.json"
    done = run_learning_side(hosts, cfg, domain_id, "realtime", 2, summary, net_env)
    assert done.returncode == 0, done.stdout + done.stderr
    valid = [it for it in json.loads(summary.read_text())["iterations"] if it["valid"]]
    assert [it["k"] for it in valid] == [0, 1]
    assert valid[1]["J"] < valid[0]["J"]
    assert all(it["loop"]["missing"] > 0 for it in valid)  # lost states, counted


def test_a_cut_link_ends_the_trial_naming_the_network_and_the_arm_holds_zero(
    hosts: TwoHosts, procs: Procs, net_env: dict[str, str], tmp_path: Path, domain_id: int
) -> None:
    cfg = configs(tmp_path, "etilc_trial_manager:\n  ros__parameters:\n    timeout_s: 3.0\n")
    start_arm_side(procs, hosts, cfg, domain_id, "realtime")
    summary = tmp_path / "summary.json"
    learner = procs.start(*hosts.python(hosts.learner, "-m", "etilc_ros.cli", "launch", *cfg, "--mode", "realtime",
                                        "--nodes", "controller,trial_manager", "--iterations", "5", "--domain-id",
                                        str(domain_id), "--json", str(summary)))
    lines = read_until(learner, "1/5")
    time.sleep(1.0)
    hosts.cut()
    cut_at = time.monotonic()
    out, _ = learner.communicate(timeout=60)
    out = "".join(lines) + out
    assert learner.returncode == 3, out
    assert time.monotonic() - cut_at < 3.0 + 10.0
    reason = json.loads(summary.read_text())["reason"]
    assert "etilc_sim stopped answering (the node, or the network to it)" in reason, reason
    # On the arm's side the simulator's watchdog holds zero effort: read what it applies now.
    probe = ("import rclpy, sys\nfrom rclpy.qos import qos_profile_sensor_data\nfrom sensor_msgs.msg import JointState\n"
             "rclpy.init()\nn = rclpy.create_node('zero_probe')\ngot = []\n"
             "n.create_subscription(JointState, '/joint_states', got.append, qos_profile_sensor_data)\n"
             "import time\nt = time.time()\n"
             "while len(got) < 20 and time.time() - t < 20: rclpy.spin_once(n, timeout_sec=0.1)\n"
             "print(list(got[-1].effort) if got else 'none')\n")
    env = {**net_env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    seen = subprocess.run(hosts.python(hosts.arm, "-c", probe), env=env, capture_output=True, text=True, timeout=60)
    assert seen.stdout.strip().splitlines()[-1] == "[0.0, 0.0]", seen.stdout + seen.stderr


def test_a_link_too_slow_for_1khz_ends_the_trial_naming_it_before_any_torque_limit(
    hosts: TwoHosts, procs: Procs, net_env: dict[str, str], tmp_path: Path, domain_id: int
) -> None:
    """500 µs each way: no command can arrive within its sample. Every iteration is invalid (never
    learned from), and after trial.max_retries the trial ends naming the link."""
    if subprocess.run(["which", "iptables-legacy"], capture_output=True).returncode != 0:
        unavailable("iptables-legacy (iptables) is not installed")
    try:
        import netfilterqueue  # noqa: F401
    except ImportError:
        unavailable("the delayer needs NetfilterQueue (pip) and libnetfilter-queue")
    cfg = configs(tmp_path, "/**:\n  ros__parameters:\n    trial: {max_retries: 1}\n")
    hosts.delay(procs, 500.0)
    start_arm_side(procs, hosts, cfg, domain_id, "realtime")
    summary = tmp_path / "summary.json"
    done = run_learning_side(hosts, cfg, domain_id, "realtime", 3, summary, net_env)
    assert done.returncode == 3, done.stdout + done.stderr
    data = json.loads(summary.read_text())
    assert "a link too slow for the sample rate" in data["reason"], data["reason"]
    assert "max_tau" not in data["reason"]
    assert [it["valid"] for it in data["iterations"]] == [False, False]
    for it in data["iterations"]:
        loop = it["loop"]
        assert loop["late"] > 0.9 * loop["ticks"]  # the arm's side: hardly a command in time
