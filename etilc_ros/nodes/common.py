"""What every node shell shares: declaring the parameter tables, executors, `main` plumbing."""

from __future__ import annotations

import argparse
import gc
import os
import signal
import sys
from typing import Callable, Iterable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterAlreadyDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from etilc_ros.laws.errors import LawError
from etilc_ros.params import ConfigError, ParamSpec, ParamValue

DIAGNOSTICS_PERIOD_S = 0.5  # /diagnostics: rejection counters and liveness, per node

_TYPES = {
    "float": Parameter.Type.DOUBLE,
    "int": Parameter.Type.INTEGER,
    "str": Parameter.Type.STRING,
    "bool": Parameter.Type.BOOL,
    "float[]": Parameter.Type.DOUBLE_ARRAY,
    "str[]": Parameter.Type.STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """`ros2 param describe` text: description, allowed range or choices, read-only flag."""
    d = ParameterDescriptor(
        name=spec.name,
        type=int(_TYPES[spec.kind].value),
        description=spec.description,
        additional_constraints=f"allowed: {spec.range_text()}",
        read_only=spec.read_only,
    )
    if spec.kind == "float" and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [
            FloatingPointRange(
                from_value=-sys.float_info.max if spec.low is None else float(spec.low),
                to_value=sys.float_info.max if spec.high is None else float(spec.high),
                step=0.0,
            )
        ]
    if spec.kind == "int" and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return d


def declare_table(node: Node, specs: Iterable[ParamSpec], section: str) -> dict[str, ParamValue]:
    """Declare every parameter of a table, each with a value, and return the validated values.

    Values from parameter files pass through the same `ParamSpec.validate` as offline
    configs, and are converted to the declared type before they are declared: rcl's parser
    reads `period_s: 2` as an integer, which rclpy would refuse for a float parameter. A bad
    value raises `ConfigError` naming the key and its range. At run time (`ros2 param set`)
    the same conversions apply (an integer for a float, an integer list for a float list),
    and a value `validate` refuses is refused with its message as the reason.

    Every parameter is declared with its value and its type, also an empty list (`[]` where it
    means "unset", e.g. `limits.effort_nm`): a parameter declared by type alone would have no
    value, and rclpy's get_parameters service then answers nothing for a whole request that
    names it, so `ros2 param dump` would print an empty table.
    """
    specs = tuple(specs)
    values: dict[str, ParamValue] = {}
    overrides = getattr(node, "_parameter_overrides", {})  # rclpy: the values of --params-file / -p
    for spec in specs:
        given = overrides.get(spec.name)  # converted here; rclpy is told to ignore it (`_declare`)
        if given is None:
            value = spec.validate(spec.default, section)
        elif given.type_ == Parameter.Type.NOT_SET:  # `[]` in a parameter file: rcl gives it no type
            value = spec.validate([] if spec.kind.endswith("[]") else None, section)
        else:
            value = spec.validate(given.value, section)
        _declare(node, Parameter(spec.name, _TYPES[spec.kind], value), descriptor(spec))
        values[spec.name] = value
    table = {s.name: s for s in specs}

    def convert(params: list[Parameter]) -> list[Parameter]:
        """Pre-set: what `validate` accepts, converted to the declared type (else left to on_set)."""
        out = []
        for p in params:
            spec = table.get(p.name)
            if spec is not None and p.type_ != _TYPES[spec.kind] and p.type_ != Parameter.Type.NOT_SET:
                try:
                    p = Parameter(p.name, _TYPES[spec.kind], spec.validate(p.value, section))
                except ConfigError:
                    pass
            out.append(p)
        return out

    def on_set(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = table.get(p.name)
            if spec is None:
                continue
            try:
                spec.validate(p.value, section)
            except ConfigError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(convert)
    node.add_on_set_parameters_callback(on_set)
    return values


def _declare(node: Node, parameter: Parameter, described: ParameterDescriptor) -> None:
    """`node.declare_parameter(name, value, descriptor)`, also for an empty list of a declared type.

    rclpy infers a parameter's type from its value (`Parameter(name, value=value)`), and takes an
    empty list for a byte array; a read-only parameter cannot be set after it is declared. So an
    empty list is declared through the call `declare_parameters` itself makes once it has built
    the parameter, here with the type given (rclpy 7.1, Jazzy).
    """
    if not (isinstance(parameter.value, list) and not parameter.value):
        node.declare_parameter(parameter.name, parameter.value, described, ignore_override=True)
        return
    if node.has_parameter(parameter.name):  # as declare_parameters refuses it
        raise ParameterAlreadyDeclaredException([parameter.name])
    described.type = parameter.type_.value
    node._declare_parameter_common([parameter], {parameter.name: described})


def steady_clock() -> Clock:
    """Wall-clock timers that keep running when `use_sim_time` stops the ROS clock (lockstep)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def make_executor() -> rclpy.executors.Executor:
    """The events executor (about 9x the messages per second of the single-threaded one here)."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def prepare_realtime(priority: int) -> str:
    """Ask for SCHED_FIFO at `priority` (before rclpy starts its threads, which inherit it).

    Real arm drivers and ros2_control loops run so; on this 2-core machine it halves the
    tail of the 1 kHz round trip. Without the privilege the node runs as a normal process.
    """
    if priority <= 0:
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        return f"normal scheduling (SCHED_FIFO {priority} refused: {err})"
    return f"SCHED_FIFO priority {priority}"


def quiet_garbage_collector() -> None:
    """Move everything built at start-up out of the collector's way (no multi-ms pauses)."""
    gc.collect()
    gc.freeze()


def split_args(args: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    """The process's own options (before `--ros-args`) and the rest, for rclpy."""
    argv = list(sys.argv[1:] if args is None else args)
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (0: normal)")
    own, rest = parser.parse_known_args(argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv)
    ros = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    return own, [*rest, *ros]


def run_nodes(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None) -> int:
    """`main` of a node process: init, build nodes, spin one executor, shut down cleanly.

    SIGINT and SIGTERM end the spin loop, not the ROS context: each node's `on_shutdown` can
    still publish (the controller commands zero effort) before the nodes are destroyed.
    """
    own, ros_args = split_args(args)
    scheduling = prepare_realtime(own.rt_priority)
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    stopping: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stopping.append(number))
    nodes: list[Node] = []
    try:
        nodes = [factory() for factory in factories]
        for node in nodes:
            node.get_logger().info(scheduling)
        quiet_garbage_collector()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        try:
            # EventsExecutor.spin() was seen to ignore its timers and signals here;
            # spin_once in a loop serves timers, messages and shutdown alike.
            loops = [getattr(node, "spin_with", None) for node in nodes]
            loop = next((fn for fn in loops if fn is not None), None)
            if loop is not None:
                loop(executor, lambda: bool(stopping))
            else:
                while rclpy.ok() and not stopping:
                    executor.spin_once(timeout_sec=0.1)
        finally:
            executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except (ConfigError, LawError) as err:  # a bad value, a checkpoint that is not one: one line
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    finally:
        for node in nodes:
            shutdown = getattr(node, "on_shutdown", None)
            if shutdown is not None:
                shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
