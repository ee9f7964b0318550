"""The plain launcher: the stack as separate processes (default) or composed in one.

`etilc launch --config config/paper.yaml [--mode auto|realtime|lockstep] [--iterations N] [--seed S]
[--in-process] [--json PATH] [--record DIR]`. The nodes read the same parameter files as the
offline run, plus one generated overlay for the command-line choices. Discovery stays on this
host and the domain ID comes from the config (`etilc_launcher.domain_id`) or `--domain-id`.

Before a realtime trial (`--mode auto`, the default where the config says realtime, or
`--mode realtime`) the launcher measures the machine: the bare round trip at 1/trial.dt_s for
`etilc_launcher.floor.duration_s` (etilc_ros/floor.py, in two child processes at the loop
nodes' SCHED_FIFO priority, on this launcher's domain) and prints one `machine: ...` line. With
`auto`, a machine that does not hold the rate (`floor.judge`) runs the trial in lockstep through
the same nodes; `realtime`, an external arm, or a stack split with `--nodes` only warn.

The launcher starts the trial through `/etilc/start_trial`, prints a line per iteration, writes
the JSON summary (also when the run cannot start), and ends every process it started (children
also die with it: PDEATHSIG).

Here: the run itself; `etilc_ros.launch.processes` starts and ends the child processes, and
`etilc_ros.launch.monitor` is the launcher's own node (`etilc_launcher`), which watches the trial.
Nothing in this package imports the command line (`etilc_ros.cli` calls `run`).
"""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence


from etilc_ros import floor, stack_lock
from etilc_ros.config import ExperimentConfig, command_line_overrides, load_config, write_node_parameter_file
from etilc_ros.params import LOOP_RELIABLE, ConfigError
from etilc_ros.summary import SummaryError, check_writable
from etilc_ros.exit_status import EXIT_ABORTED, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, EXIT_TERMINATED
from etilc_ros.launch.processes import Processes, die_with_parent, recorder_child

NODE_MODULES = {
    "etilc_sim": "etilc_ros.nodes.sim",
    "etilc_controller": "etilc_ros.nodes.controller",
    "etilc_trial_manager": "etilc_ros.nodes.trial_manager",
}
REALTIME_NODES = ("etilc_sim", "etilc_controller")  # the 1 kHz loop: SCHED_FIFO when allowed
DEFAULT_RT_PRIORITY = 40


class LaunchError(RuntimeError):
    """The stack could not be started or stopped as asked."""


@dataclass
class LaunchOptions:
    config_paths: list[str]
    mode: str | None = None  # auto, realtime, lockstep; None: auto where the config says realtime
    iterations: int | None = None
    seed: int | None = None
    law: str | None = None
    in_process: bool = False
    json_path: str | None = None
    record_dir: str | None = None
    domain_id: int | None = None
    quiet: bool = False
    checkpoint_dir: str | None = None
    replay: str | None = None  # a checkpoint directory whose memory runs with learning off
    rt_priority: int = DEFAULT_RT_PRIORITY
    nodes: tuple[str, ...] | None = None  # a subset of sim, controller, trial_manager, recorder; () = none


def ros_environment(config: ExperimentConfig, domain_id: int | None) -> dict[str, str]:
    """The ROS environment of every child: the domain and the discovery of `etilc_launcher`."""
    launcher = config.launcher
    env = {"ROS_DOMAIN_ID": str(launcher.domain_id if domain_id is None else domain_id)}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET" if launcher.discovery == "subnet" else "LOCALHOST"
    if launcher.discovery == "static":
        env["ROS_STATIC_PEERS"] = ";".join(launcher.static_peers)
    return env


# How long the launcher listens for another stack before starting its own. A stack that has been up
# a while answers a newcomer only at its next participant announcement, which Fast DDS sends every
# 3 s: a 1.5 s wait missed one up 1.5 s 8 times in 20 (docs/safety.md).
STACK_PROBE_S = 4.0
STACK_PROBE_ENV = "ETILC_STACK_PROBE_S"  # seconds to listen instead; 0: this host's locks alone decide


def stack_probe_seconds() -> float:
    """How long the DDS probe listens: `$ETILC_STACK_PROBE_S` (a number of seconds >= 0), else 4 s.
    0 skips it, for a host whose every stack takes the file locks (the test suite: one domain per
    test, held by a lock)."""
    text = os.environ.get(STACK_PROBE_ENV, "").strip()
    if not text:
        return STACK_PROBE_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 0.0 or value == float("inf"):
        raise LaunchError(f"{STACK_PROBE_ENV}={text!r} is not a number of seconds >= 0 (default {STACK_PROBE_S:g})")
    return value
SHAREABLE_NODES = ("etilc_recorder", "etilc_domain_probe")  # may be on the domain already


def etilc_nodes_on_domain(listen_s: float = STACK_PROBE_S) -> list[str]:
    """Names of etilc nodes already on this process's ROS domain (another stack), after
    listening up to `listen_s` for discovery; a recorder started alone is not a stack."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node("etilc_domain_probe", context=context, start_parameter_services=False)
        found: list[str] = []
        deadline = time.monotonic() + listen_s
        while time.monotonic() < deadline:
            time.sleep(0.1)
            found = sorted({n for n in node.get_node_names() if n.startswith("etilc_") and n not in SHAREABLE_NODES})
            if found:  # let the rest of that stack show up too, to name it whole
                deadline = min(deadline, time.monotonic() + 0.3)
        node.destroy_node()
        return found
    finally:
        rclpy.try_shutdown(context=context)


STATUS_NAMES = {EXIT_OK: "done", EXIT_ABORTED: "aborted", EXIT_ERROR: "failed", EXIT_INTERRUPTED: "interrupted",
                EXIT_TERMINATED: "interrupted"}


def check_checkpoint_dir(directory: Path, config: ExperimentConfig) -> int:
    """The iteration a run with this checkpoint directory starts at (0 without a checkpoint).

    The directory is created if needed and must be writable; a checkpoint there that is not one
    of this law on this arm's grid is refused with one line naming the file and why.
    """
    from etilc_ros.config import make_law
    from etilc_ros.control.checkpoint import CheckpointError, load_checkpoint, memory_path

    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".etilc-", suffix=".probe"):
            pass
    except OSError as err:
        raise LaunchError(f"checkpoint_dir {directory} is not writable: {err.strerror or err}") from err
    law = make_law(config.controller, config.shared)
    path = memory_path(directory, law.name)
    if not path.exists():
        return 0
    try:
        return load_checkpoint(path, law, config.shared).iteration
    except CheckpointError as err:
        raise LaunchError(str(err)) from err


def check_replay_dir(directory: str, config: ExperimentConfig) -> int:
    """`--replay DIR`: the iteration the memory learned there continues at; refused (one line)
    when DIR does not exist, holds no memory of the law, or was learned on another arm or grid.
    Nothing is created or written there."""
    from etilc_ros.config import make_law
    from etilc_ros.control.checkpoint import CheckpointError, replay_memory

    try:
        return replay_memory(directory, make_law(config.controller, config.shared), config.shared).iteration
    except CheckpointError as err:
        raise LaunchError(str(err)) from err


def select_nodes(options: LaunchOptions, with_sim: bool) -> tuple[str, ...]:
    """The nodes this launcher starts: `--nodes`, else the whole stack (the simulator only when it
    is the arm, the recorder with `--record`)."""
    if options.nodes is None:
        return tuple(n for n, on in (("sim", with_sim), ("controller", True), ("trial_manager", True),
                                     ("recorder", options.record_dir is not None)) if on)
    if "sim" in options.nodes and not with_sim:
        raise LaunchError("--nodes sim: arm.driver is external, there is no simulator to start")
    if "recorder" in options.nodes and options.record_dir is None:
        raise LaunchError("--nodes recorder needs --record DIR")
    if options.in_process:
        raise LaunchError("--in-process composes the whole stack; it does not take --nodes")
    return options.nodes


def serve_arm_side(config: ExperimentConfig, processes: Processes, say: Callable[[str], None],
                   stopping: Callable[[], bool]) -> tuple[int, str]:
    """The side that starts no trial (e.g. `--nodes sim` on the arm's host): wait until the other
    side's controller and trial manager appear, then keep the nodes running until a signal or
    until one of them exits."""
    import rclpy

    needed = {"etilc_controller", "etilc_trial_manager"}
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node("etilc_domain_probe", context=context, start_parameter_services=False)
        deadline = time.monotonic() + config.launcher.startup_timeout_s
        missing = needed
        while time.monotonic() < deadline:
            missing = needed - set(node.get_node_names())
            exited = processes.exited()
            if exited or not missing or stopping():
                break
            time.sleep(0.2)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    if stopping():
        return EXIT_INTERRUPTED, "interrupted"
    if missing and not processes.exited():
        reason = (f"the other side's {', '.join(sorted(missing))} did not appear within "
                  f"{config.launcher.startup_timeout_s:g} s (etilc_launcher.startup_timeout_s): check discovery "
                  f"({config.launcher.discovery}) and ROS_DOMAIN_ID")
        say(f"ERROR: {reason}")
        return EXIT_ERROR, reason
    say("the other side is up: serving the arm (Ctrl-C to stop)")
    while not stopping():
        exited = processes.exited()
        if exited:
            name, code = next(iter(exited.items()))
            reason = f"{name} exited with status {code}"
            say(f"ERROR: {reason}" if code else reason)
            return (EXIT_ERROR if code else EXIT_OK), reason
        time.sleep(0.2)
    return EXIT_INTERRUPTED, "interrupted"


@dataclass
class RunRecord:
    """What a launch knows so far, for its JSON summary: also that of a run that fails before its
    stack starts (a bad value, an occupied domain, a checkpoint that is not one, ...)."""

    options: LaunchOptions
    json_path: Path | None = None
    config: ExperimentConfig | None = None
    mode_requested: str | None = None  # auto, realtime or lockstep
    mode: str | None = None  # what ran (or would have): realtime or lockstep
    floor: dict[str, Any] | None = None  # the machine's bare round trip (etilc_ros.floor.summary_fields)
    first_iteration: int = 0
    checkpoint_dir: Path | None = None
    locks: stack_lock.StackLocks | None = None
    written: bool = False

    def document(self, status: str, reason: str, iterations: list[dict[str, object]]) -> dict[str, Any]:
        """The JSON summary: `status` (done, aborted, failed, interrupted), `reason`, the iterations."""
        from etilc_ros.summary import summary

        config = self.config
        law = config.controller.law if config is not None else self.options.law
        shown = ({**config.as_dict(), "mode": self.mode, "in_process": self.options.in_process} if config is not None
                 else {"sources": list(self.options.config_paths)})
        return summary(law, shown, iterations, status=status, reason=reason, aborted=status == "aborted",
                       first_iteration=self.first_iteration,
                       checkpoint_dir=None if self.checkpoint_dir is None else str(self.checkpoint_dir),
                       replay=self.options.replay is not None,
                       mode=self.mode, mode_requested=self.mode_requested, floor=self.floor)

    def write(self, status: str, reason: str, iterations: list[dict[str, object]], say: Callable[[str], None]) -> None:
        """Write the summary once, where `--json` asked (a path that cannot be written is skipped:
        the error that says so is the run's)."""
        if self.written or self.options.json_path is None:
            return
        from etilc_ros.summary import write_summary

        if self.json_path is None:
            try:
                self.json_path = check_writable(self.options.json_path)
            except SummaryError:
                return
        self.written = True
        say(f"summary: {write_summary(self.json_path, self.document(status, reason, iterations))}")


class Terminated(Exception):
    """SIGTERM before the stack's own signal handling is in place (while measuring the machine)."""


def _raise_terminated(_number: int, _frame: object) -> None:
    raise Terminated()


def run(options: LaunchOptions) -> int:
    """Start the stack, run the trial, write the summary; the exit status of `etilc launch`.

    The JSON summary is written on every exit, with `status` (done, aborted, failed,
    interrupted) and `reason`: 0 done, 3 aborted (a bound, or a node that stopped answering),
    1 failed (a node or the recorder died, the recorder stalled, or the run could not start: the
    `LaunchError` or `ConfigError` is raised again after the summary is written), 130 on SIGINT,
    143 on SIGTERM.
    """
    record = RunRecord(options)
    say = (lambda _msg: None) if options.quiet else (lambda msg: print(msg, flush=True))
    import threading

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if main_thread else None
    try:
        return _run(options, record, say)
    except (LaunchError, ConfigError) as err:
        record.write("failed", str(err), [], say)
        raise
    except KeyboardInterrupt:
        record.write("interrupted", "interrupted by SIGINT", [], say)
        raise
    except Terminated:
        print("interrupted (SIGTERM)", file=sys.stderr)
        record.write("interrupted", "interrupted by SIGTERM", [], say)
        return EXIT_TERMINATED
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
        if record.locks is not None:
            record.locks.release()  # every child has ended: the domain is free for another stack


def check_record_dir(path: str) -> Path:
    """`--record DIR`: the recorder creates a new bag there, so DIR must not exist and its nearest
    existing parent must be a writable directory; refused before anything starts, naming the path."""
    target = Path(path)
    if target.exists() or target.is_symlink():
        what = ("a bag" if (target / "metadata.yaml").exists() else "a directory" if target.is_dir() else "a file")
        raise LaunchError(f"--record {path} exists already ({what}): the recorder writes a new bag, "
                          f"give a path that does not exist")
    parent = target.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise LaunchError(f"--record {path} cannot be created: {parent} is not a writable directory")
    return target


def requested_mode(options: LaunchOptions, config_mode: str) -> str:
    """`--mode`, else `auto` where the config asks for realtime (lockstep stays lockstep)."""
    if options.mode is not None:
        return options.mode
    return "auto" if config_mode == "realtime" else "lockstep"


def measures_machine(mode: str, selected: Sequence[str]) -> bool:
    """A realtime trial whose loop (simulator or controller) runs on this host is measured first."""
    return mode == "realtime" and bool({"sim", "controller"} & set(selected))


def choose_mode(requested: str, holds: bool, rate: str, *, with_sim: bool, split: bool) -> tuple[str, str]:
    """The mode a realtime trial runs in after the machine was measured, and the line to print
    ('' when it holds the rate). Only `auto` with the simulator, the whole stack on this host,
    falls back to lockstep: an external arm runs on its own clock, and the two sides of a stack
    split with `--nodes` must agree on the mode."""
    if holds:
        return "realtime", ""
    if requested == "auto" and with_sim and not split:
        return "lockstep", (f"machine: cannot hold {rate}: running the trial in lockstep instead (the same nodes, one "
                            f"sample per command, no deadline; --mode realtime forces realtime)")
    if not with_sim:
        why = "the external arm runs on its own clock, so there is no lockstep fallback"
    elif split:
        why = "a stack split with --nodes runs realtime on both sides (no lockstep fallback)"
    else:
        why = "running realtime as --mode realtime asks (--mode auto falls back to lockstep)"
    return "realtime", f"WARNING: this machine cannot hold {rate}; {why}: expect late samples and invalid iterations"


def measure_machine(config: ExperimentConfig, rt_priority: int, say: Callable[[str], None]
                    ) -> tuple[floor.FloorFigures, floor.FloorVerdict]:
    """The bare round trip at the trial's rate for `etilc_launcher.floor.duration_s`, in two child
    processes at the loop nodes' priority on this launcher's domain; prints one line. Discovery
    stays on this host whatever `etilc_launcher.discovery` says: it is this machine that is
    measured (the other side of a two-host stack measures its own, on the same domain)."""
    rate_hz = 1.0 / config.shared.grid.dt_s
    env = {k: v for k, v in os.environ.items() if k != "ROS_STATIC_PEERS"}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        figures = floor.measure(config.launcher.floor_duration_s, rate_hz, rt_priority, env, preexec=die_with_parent)
    except floor.FloorError as err:
        raise LaunchError(f"the machine could not be measured: {err}") from err
    verdict = floor.judge(figures, config.launcher.floor, config.shared.max_bad_samples)
    say(floor.describe(figures, verdict))
    return figures, verdict


def _run(options: LaunchOptions, record: RunRecord, say: Callable[[str], None]) -> int:
    cli_mode = None if options.mode is None else ("realtime" if options.mode == "auto" else options.mode)
    over: dict[str, dict[str, Any]] = command_line_overrides(
        law=options.law, iterations=options.iterations, seed=options.seed, mode=cli_mode
    )
    run_dir = Path(tempfile.mkdtemp(prefix="etilc-launch-"))
    config = load_config(options.config_paths, over)  # a bad value fails here, before any process
    record.config = config
    record.mode_requested = requested_mode(options, config.sim.mode)
    record.mode = config.sim.mode
    try:
        record.json_path = check_writable(options.json_path) if options.json_path else None
    except SummaryError as err:
        raise LaunchError(str(err)) from err
    arm = config.shared.arm
    with_sim = arm.driver == "sim"
    selected = select_nodes(options, with_sim)
    if "recorder" in selected:
        check_record_dir(str(options.record_dir))
    if options.replay is not None:
        if options.checkpoint_dir is not None:
            raise LaunchError("--replay runs the memory of its directory and writes none: it takes no --checkpoint-dir")
        checkpoints = Path(options.replay).resolve()
        record.checkpoint_dir = checkpoints
        first = check_replay_dir(options.replay, config)
    else:
        checkpoints = Path(options.checkpoint_dir or config.controller.checkpoint_dir or run_dir / "checkpoints").resolve()
        record.checkpoint_dir = checkpoints
        first = check_checkpoint_dir(checkpoints, config)
    record.first_iteration = first
    env_extra = ros_environment(config, options.domain_id)
    os.environ.update(env_extra)
    watching = options.nodes is None or "trial_manager" in selected or not selected  # this side starts the trial
    mine = {f"etilc_{n}" for n in selected} | ({"etilc_launcher"} if watching else set())
    domain = env_extra["ROS_DOMAIN_ID"]
    # On this host a lock decides at once (discovery can be slow on a loaded machine); the DDS
    # probe then looks for a stack on other hosts of the domain.
    locks, held = stack_lock.claim(domain, mine, exclusive_domain=options.nodes is None)
    if held:
        pids = ", ".join(sorted({str(pid) for pid in held.values()}))
        raise LaunchError(f"ROS_DOMAIN_ID={domain} already has an etilc stack ({', '.join(sorted(held))}; etilc launch "
                          f"PID {pids} on this host): stop it, or start this one on another domain with --domain-id")
    record.locks = locks
    listen_s = stack_probe_seconds()
    others = [n for n in etilc_nodes_on_domain(listen_s) if n in mine or options.nodes is None] if listen_s else []
    if others:
        raise LaunchError(f"ROS_DOMAIN_ID={domain} already has an etilc stack ({', '.join(others)}): "
                          f"stop it, or start this one on another domain with --domain-id")

    # Can this machine hold the rate? Measured where the 1 kHz loop runs here, before any node starts.
    if measures_machine(record.mode, selected):
        figures, verdict = measure_machine(config, options.rt_priority, say)
        record.floor = floor.summary_fields(figures, verdict, config.launcher.floor, config.shared.max_bad_samples)
        record.mode, message = choose_mode(record.mode_requested, verdict.holds, f"{figures.rate_hz:g} Hz",
                                           with_sim=with_sim, split=options.nodes is not None)
        if message:
            say(message)
    over["etilc_sim"]["mode"] = record.mode
    over["etilc_controller"]["checkpoint_dir"] = str(checkpoints)
    over["etilc_controller"]["replay"] = options.replay is not None
    over["etilc_trial_manager"]["first_iteration"] = first
    if options.record_dir is not None and record.mode == "lockstep":  # the loop can wait: record it all
        over.setdefault("/**", {})[LOOP_RELIABLE] = True  # reliable loop publishers (docs/recording.md)
    config = load_config(options.config_paths, over)
    record.config = config
    mode = config.sim.mode
    lockstep = mode == "lockstep"
    # The nodes read one file of validated values, each of its declared type (not the user's files).
    # Only the controller reads ROS time (its stamp check); the trial manager and the launcher's
    # monitor time everything on the steady clock, and with use_sim_time each would take every
    # /clock message (1 kHz in lockstep) for nothing.
    parameters = write_node_parameter_file(run_dir / "parameters.yaml", config, {
        "etilc_controller": {"use_sim_time": lockstep}, "etilc_trial_manager": {"use_sim_time": False}})
    ros_args = ["--ros-args", "--params-file", str(parameters)]

    from etilc_ros.launch.monitor import MonitorNode, spin_monitor

    say(
        f"etilc launch: law {config.controller.law}, {config.trial.iterations} iterations, seed {config.trial.seed}, "
        f"{mode}, {'in-process' if options.in_process else 'multi-process'}, "
        f"motion {config.shared.reference.describe()}, ROS_DOMAIN_ID={env_extra['ROS_DOMAIN_ID']}, logs in {run_dir}"
    )
    if options.nodes is not None:
        say(f"nodes here: {', '.join(selected) or 'none'} (discovery {config.launcher.discovery}); "
            f"{'this side starts the trial' if watching else 'the trial is started on the other side'}")
    if options.replay is not None:
        say(f"replay: the memory of {checkpoints} (learned in iterations 0..{first - 1}), learning off: iterations "
            f"{first}..{first + config.trial.iterations - 1} run it as it is, nothing is written")
    elif first:
        say(f"resuming at iteration {first} from {checkpoints}")
    if not with_sim:
        reset = f"trigger {arm.reset_service}" if arm.reset == "trigger" else f"homing to {list(arm.homing.home_q_rad)}" \
            if arm.homing else arm.reset
        say(f"arm: external driver, state {arm.state_topic}, command {arm.command_topic}, reset {reset}")
    # SCHED_FIFO only for the wall-clock loop: lockstep runs flat out and must not starve the host.
    rt_priority = options.rt_priority if mode == "realtime" else 0
    processes = Processes()
    record_argv = None
    if "recorder" in selected:
        from etilc_ros.recording.topics import arm_topics

        record_argv = [sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", options.record_dir,
                       "--ready-after", arm.state_topic]  # a state came: the arm's publisher sends to the recorder
        for topic in arm_topics(arm.state_topic, arm.command_topic, arm.command_stamped):
            record_argv += ["--topic", topic]
    status, reason = EXIT_ERROR, ""
    monitor: MonitorNode | None = None
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    signals: list[int] = []

    def on_signal(number: int, _frame: object) -> None:
        """Ask every loop to stop (raising here would land inside an rclpy callback)."""
        if not signals:
            signals.append(number)
            if monitor is not None:
                monitor.interrupt(number)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if record_argv is not None:
            processes.start("etilc_recorder", record_argv + ros_args, {**os.environ}, run_dir, preexec=recorder_child)
        if options.in_process:
            from etilc_ros.nodes.controller import ControllerNode
            from etilc_ros.nodes.sim import SimNode
            from etilc_ros.nodes.trial_manager import TrialManagerNode

            from etilc_ros.nodes.common import prepare_realtime, quiet_garbage_collector

            scheduling = prepare_realtime(rt_priority)  # the whole process holds the loop
            rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
            try:
                from etilc_ros.nodes.intra import IntraProcessLink

                link = IntraProcessLink() if with_sim else None  # state and command handed over in-process
                nodes = ([SimNode(intra=link)] if with_sim else []) + [ControllerNode(intra=link), TrialManagerNode()]
                nodes[0].get_logger().info(scheduling)
                quiet_garbage_collector()
                monitor = MonitorNode(config, say=say, processes=processes, wait_for_recorder=record_argv is not None)
                if signals:
                    monitor.interrupt(signals[0])
                status = spin_monitor(monitor, nodes)
            finally:
                rclpy.try_shutdown()
        else:
            for name, module in NODE_MODULES.items():
                if name.removeprefix("etilc_") not in selected:
                    continue  # an external driver, or a node of the other host
                own = ["--rt-priority", str(rt_priority)] if name in REALTIME_NODES else []
                processes.start(name, [sys.executable, "-m", module, *own, *ros_args], {**os.environ}, run_dir)
            if not watching:
                status, reason = serve_arm_side(config, processes, say, lambda: bool(signals))
            else:
                rclpy.init(args=["--ros-args", "-p", "use_sim_time:=false"], signal_handler_options=SignalHandlerOptions.NO)
                try:
                    monitor = MonitorNode(config, say=say, processes=processes,
                                          wait_for_recorder=record_argv is not None)
                    if signals:
                        monitor.interrupt(signals[0])
                    status = spin_monitor(monitor, [])
                finally:
                    rclpy.try_shutdown()
        if monitor is not None:
            reason = monitor.reason
        if signals:
            name = signal.Signals(signals[0]).name
            say(f"interrupted ({name}): stopping the stack")
            status, reason = (EXIT_INTERRUPTED if signals[0] == signal.SIGINT else EXIT_TERMINATED), f"interrupted by {name}"
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the clean stop short
            signal.signal(sig, signal.SIG_IGN)
        codes = processes.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    recorder_code = codes.get("etilc_recorder")
    if recorder_code not in (None, 0) and status == EXIT_OK:
        status, reason = EXIT_ERROR, f"etilc_recorder exited with status {recorder_code}: the bag may be incomplete"
        say(f"ERROR: {reason}")
    record.write(STATUS_NAMES.get(status, "failed"), reason, monitor.iterations if monitor is not None else [], say)
    if status not in (EXIT_OK, EXIT_INTERRUPTED, EXIT_TERMINATED):
        for name in processes.children:
            log = run_dir / f"{name}.log"
            if log.exists():
                tail = log.read_text(errors="replace").splitlines()[-5:]
                if tail:
                    print(f"--- last lines of {log}:", *tail, sep="\n", file=sys.stderr)
    return status

