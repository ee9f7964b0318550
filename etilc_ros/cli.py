"""`etilc offline | launch | report | sweep`: the command line.

Errors of the project's own kinds end in `ERROR: ...` and exit status 1; a diverged run exits 2;
`launch` and `offline` exit 3 when the trial is aborted (a bound passed, an invalid iteration, or,
launched, a node that stopped answering);
a usage error (unknown option, bad option value such as `--iterations 0`, `--domain-id 300` or
`--rt-priority 100`) prints the usage and exits 64 (`EXIT_USAGE`).

Every command's options are defined here, and each command imports its implementation only
when it runs: `etilc --help` and a usage error load neither numpy nor scipy nor ROS
(bench/cli_startup.py times them). Nothing the commands run imports this module.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Callable, NoReturn, Sequence

from etilc_ros.exit_status import EXIT_ABORTED, EXIT_DIVERGED, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_USAGE
from etilc_ros.params import LAUNCHER, LAW_NAMES, TABLES, TRIAL, ConfigError


class UsageParser(argparse.ArgumentParser):
    """argparse with its own exit status for usage errors (argparse's 2 is "diverged" here)."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


NODE_CHOICES = ("sim", "controller", "trial_manager", "recorder")


def node_list(text: str) -> tuple[str, ...]:
    """`--nodes`: a comma list of NODE_CHOICES, or `none`."""
    if text.strip() == "none":
        return ()
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in NODE_CHOICES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"must be 'none' or a comma list of {', '.join(NODE_CHOICES)}, got {text!r}")
    return names


def table_integer(section: str, name: str) -> Callable[[str], int]:
    """An option's argparse type, checked like the config key `section.name` (its range, its
    message): a value out of range is a usage error (exit 64), before anything starts."""
    spec = next(s for s in TABLES[section] if s.name == name)

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in {spec.range_text()}, got {text!r}") from None
        try:
            return int(spec.validate(value, section))  # type: ignore[arg-type]
        except ConfigError:
            raise argparse.ArgumentTypeError(f"must be in {spec.range_text()} (as {section}.{name}), got {value}") from None

    parse.__name__ = name
    return parse


domain_id = table_integer(LAUNCHER, "domain_id")  # `--domain-id`: ROS allows 0..232
iterations = table_integer(TRIAL, "iterations")  # `--iterations` of offline, launch and sweep: at least 1
seed = table_integer(TRIAL, "seed")
RT_PRIORITY_RANGE = (0, 99)  # SCHED_FIFO's 1..99; 0 asks for normal scheduling (prepare_realtime)


def rt_priority(text: str) -> int:
    """`--rt-priority`: a SCHED_FIFO priority 1..99, or 0 for normal scheduling."""
    low, high = RT_PRIORITY_RANGE
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [{low}, {high}], got {text!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"must be in [{low}, {high}] (a SCHED_FIFO priority 1-99, or 0 for normal "
                                         f"scheduling), got {value}")
    return value


def _config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", action="append", required=True, metavar="YAML",
                        help="ROS 2 parameter file; repeat to overlay (later files win)")
    parser.add_argument("--law", choices=LAW_NAMES, help="override the config's law")
    parser.add_argument("--iterations", type=iterations, metavar="N", help="iterations N, at least 1 (default: the config's)")
    parser.add_argument("--seed", type=seed, metavar="S", help="seed of the random initial states (default: the config's)")
    parser.add_argument("--json", metavar="PATH", help="write the JSON summary here")


def _memory_args(parser: argparse.ArgumentParser, checkpoint_help: str) -> None:
    """`--checkpoint-dir` (learn, keep the memory, resume) or `--replay` (run a learned memory, learning off)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--checkpoint-dir", metavar="DIR", help=checkpoint_help)
    group.add_argument("--replay", metavar="CHECKPOINT_DIR",
                       help="run the motion with the memory learned in CHECKPOINT_DIR (a --checkpoint-dir) and learning "
                            "off: the law's feedback and that memory, nothing updated or written, J_k of every iteration")


def cmd_offline(args: argparse.Namespace) -> int:
    from etilc_ros.config import command_line_overrides, load_config
    from etilc_ros.control.checkpoint import CheckpointError
    from etilc_ros.experiment import DivergenceError, IterationResult, OfflineExperiment, TrialAborted
    from etilc_ros.summary import SummaryError, check_writable, summary, write_summary

    over = command_line_overrides(law=args.law, iterations=args.iterations, seed=args.seed)
    if args.replay is not None:  # the summary's config says what ran, as the launcher's does
        over["etilc_controller"].update(checkpoint_dir=args.replay, replay=True)
    config = load_config(args.config, over)
    try:
        if args.json:
            check_writable(args.json)
    except SummaryError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return EXIT_ERROR
    try:
        experiment = OfflineExperiment(config, checkpoint_dir=args.checkpoint_dir, replay=args.replay)
    except CheckpointError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return EXIT_ERROR
    n = config.trial.iterations
    law = config.controller.law
    print(f"etilc offline: law {law}, {n} iterations, seed {config.trial.seed}, dt {config.shared.grid.dt_s:g} s, "
          f"motion {config.shared.reference.describe()}")
    first = experiment.first_iteration
    if args.replay:
        print(f"replay: the memory of {args.replay} (learned in iterations 0..{first - 1}), learning off: iterations "
              f"{first}..{first + n - 1} run it as it is, nothing is written")
    elif first:
        print(f"resuming at iteration {first} from {args.checkpoint_dir}")
    print(f"{'k':>4}  {'J_k (rad)':>12}  {'max|tau| (N m)':>14}  {'int s^T s dt':>12}  {'wall (s)':>8}")
    rows: list[dict[str, object]] = []
    start = time.monotonic()
    status, reason = 0, ""

    def show(result: IterationResult) -> None:
        rows.append(result.as_dict())
        s_sq = result.proof.s_sq_integral
        s_text = "-" if s_sq is None else f"{s_sq:.4e}"
        verdict = "" if result.valid else f"  INVALID: {result.reason}"
        print(f"{result.k:>4}  {result.j:>12.6f}  {result.max_abs_tau:>14.3f}  {s_text:>12}  "
              f"{time.monotonic() - start:>8.2f}{verdict}", flush=True)

    try:
        experiment.run(n, show)
    except TrialAborted as err:  # as the trial manager ends a trial (etilc_ros/control/trial.py)
        print(f"aborted: {err.reason}", file=sys.stderr)
        status, reason = EXIT_ABORTED, err.reason
    except DivergenceError as err:
        print(f"ERROR: {err}; stopping after {len(rows)} completed iterations", file=sys.stderr)
        status, reason = EXIT_DIVERGED, str(err)
    except KeyboardInterrupt:
        print(f"interrupted after {len(rows)} completed iterations", file=sys.stderr)
        status, reason = EXIT_INTERRUPTED, "interrupted by SIGINT"
    if args.json:
        names = {0: "done", EXIT_ABORTED: "aborted", EXIT_DIVERGED: "diverged", EXIT_INTERRUPTED: "interrupted"}
        out = summary(law, config.as_dict(), rows, status=names[status], reason=reason, diverged=status == EXIT_DIVERGED,
                      replay=experiment.replay, first_iteration=first,
                      checkpoint_dir=args.replay or args.checkpoint_dir)
        print(f"summary: {write_summary(args.json, out)}")
    if rows and status == 0:
        j_first, j_last = rows[0]["J"], rows[-1]["J"]
        print(f"J_{rows[0]['k']} = {j_first:.6f}, J_{rows[-1]['k']} = {j_last:.6f}, "
              f"ratio {float(j_last) / float(j_first):.3f}")  # type: ignore[arg-type]
    return status


def cmd_launch(args: argparse.Namespace) -> int:
    from etilc_ros.launch import LaunchError, LaunchOptions, run

    options = LaunchOptions(
        config_paths=args.config, mode=args.mode, iterations=args.iterations, seed=args.seed, law=args.law,
        in_process=args.in_process, json_path=args.json, record_dir=args.record, domain_id=args.domain_id,
        nodes=args.nodes,
        rt_priority=args.rt_priority, checkpoint_dir=args.checkpoint_dir, replay=args.replay,
    )
    try:
        return run(options)
    except LaunchError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return EXIT_ERROR


def cmd_report(args: argparse.Namespace) -> int:
    from etilc_ros.report import cmd_report as report

    return report(args)


def cmd_sweep(args: argparse.Namespace) -> int:
    from etilc_ros.sweep import cmd_sweep as sweep

    return sweep(args)


def build_parser() -> argparse.ArgumentParser:
    parser = UsageParser(prog="etilc", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    offline = sub.add_parser("offline", help="run the experiment without ROS (section VI)")
    _config_args(offline)
    _memory_args(offline, "keep the learned memory here after each valid iteration; a memory found there is resumed")
    offline.set_defaults(func=cmd_offline)
    launch = sub.add_parser("launch", help="run the experiment through the ROS 2 stack")
    _config_args(launch)
    launch.add_argument("--mode", choices=("auto", "realtime", "lockstep"),
                        help="auto: measure the machine's bare round trip at the trial's rate, run realtime if it holds "
                             "the rate, else lockstep; realtime: measure, warn, run realtime anyway; lockstep: one sample "
                             "per command, nothing measured (default: auto where the config says realtime, else lockstep)")
    launch.add_argument("--in-process", action="store_true", help="compose all nodes in one process")
    launch.add_argument("--nodes", type=node_list, metavar="LIST",
                        help="start only these of sim,controller,trial_manager,recorder (e.g. 'sim' on the arm's host, "
                             "'controller,trial_manager' on the other); 'none': only start the trial and watch it")
    launch.add_argument("--record", metavar="DIR", help="record a rosbag2 bag of the run into DIR")
    launch.add_argument("--domain-id", type=domain_id, metavar="ID",
                        help="ROS_DOMAIN_ID, 0..232 (default: etilc_launcher.domain_id)")
    _memory_args(launch, "where the controller saves its memory after each iteration (default: the run's log dir); "
                         "a memory found there is resumed")
    launch.add_argument("--rt-priority", type=rt_priority, default=40, metavar="P",
                        help="SCHED_FIFO priority 1-99 of the simulator and controller processes and of the machine's "
                             "measurement (0: normal scheduling; default 40; refused by the system: normal)")
    launch.set_defaults(func=cmd_launch)
    report = sub.add_parser("report", help="figures and a J_k summary from recorded bags",
                            description="The paper's figures (PNG) and summary.md with the J_k table from bags "
                                        "recorded by `etilc launch --record` (docs/recording.md).")
    report.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag directory (etilc launch --record)")
    report.add_argument("--out", required=True, metavar="DIR", help="where the PNGs and summary.md go")
    report.add_argument("--config", action="append", metavar="YAML",
                        help="parameter file(s) of the run, for q_d and t_eps (default config/paper.yaml)")
    report.set_defaults(func=cmd_report)
    sweep = sub.add_parser("sweep", help="run a grid of settings x seeds offline, vectorized")
    sweep.add_argument("--config", action="append", required=True, metavar="YAML",
                       help="ROS 2 parameter file; repeat to overlay (later files win)")
    sweep.add_argument("--set", action="append", metavar="KEY=V1,V2,...",
                       help="a parameter and its values (YAML, e.g. gains.gamma3=2,20 or feedback.kp=[100,20],[200,40]), "
                            "or overlay=FILE,none,... (parameter files); repeat for a cartesian product")
    sweep.add_argument("--seeds", required=True, metavar="A-B", help="seeds of the random initial states, A to B")
    sweep.add_argument("--iterations", type=iterations, required=True, metavar="N", help="iterations per trial, at least 1")
    sweep.add_argument("--law", choices=LAW_NAMES, help="override the config's law")
    sweep.add_argument("--json", required=True, metavar="OUT", help="write every run's J_k, max|tau|, ... here")
    sweep.add_argument("--out", metavar="DIR", help="also write DIR/J.png and DIR/summary.md")
    sweep.set_defaults(func=cmd_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
