"""The recorder against its target: 2-3 kHz of loop messages (1 kHz states + 1 kHz commands,
+ 1 kHz /clock in lockstep) without losing one, at a small CPU cost.

- synthetic: the recorder process (`python -m etilc_ros.nodes.recorder`) against the synthetic
  stand-in (`python -m etilc_ros.recording.synthetic`) at several rates; per rate: messages
  published and recorded, lost (published - recorded), the recorder's own count of
  publication-sequence gaps, and its CPU time per message (utime+stime from /proc, from "ready"
  to the end of publishing);
- compare (default, `--compare-iterations N`): the same realtime `etilc launch` run without and
  with `--record`: late-command fraction and p99 latency of each, and for the recorded one the
  messages per second in the bag and the loop messages dropped (targets: zero drops, late
  fraction no worse than without), `--compare-pairs` times in alternating order, with the
  median of the pairs' ratios;
- stack (`--stack`): `etilc launch --mode lockstep|realtime --record DIR`, then per iteration
  the commanded samples against the states in the bag, and the time `etilc report` takes;
- signals (`--signal-trials N`): the recorder with one full iteration and half of the next in
  its open part, then SIGINT twice, `--signal-gap-ms` apart (a terminal's Ctrl-C to the process
  group, then the launcher's own): messages lost, exit statuses, tracebacks, `.tmp` files left.

Each run gets its own ROS_DOMAIN_ID and stays on this host. The machine is shared and noisy:
quote medians. Run: `.venv/bin/python bench/record.py [--rates 1000 2000 3000 5000]
[--seconds 10] [--repeats 3] [--stack] [--stack-iterations 3]`.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rosbags.rosbag2 import Reader  # noqa: E402

from etilc_msgs_py import names  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def env_for(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONUNBUFFERED": "1"}


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime


def wait_line(proc: subprocess.Popen[str], text: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if text in line:
            return line
    raise SystemExit(f"no {text!r} from the recorder")


def end(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout_s: float = 30.0) -> str:
    if proc.poll() is None:
        os.kill(proc.pid, sig)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=5.0)
    return out or ""


def synthetic_run(rate: int, seconds: float, storage: str) -> dict[str, float]:
    domain = random.randrange(100, 200)
    env = env_for(domain)
    samples = int(rate * seconds / 2)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        rec = subprocess.Popen([sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", str(bag), "--storage", storage],
                               cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            wait_line(rec, "etilc_recorder: recording", 30.0)
            cpu0 = cpu_s(rec.pid)
            pub = subprocess.run([sys.executable, "-m", "etilc_ros.recording.synthetic", "--iterations", "2",
                                  "--samples", str(samples), "--rate", str(rate)],
                                 cwd=REPO, env=env, capture_output=True, text=True, timeout=seconds * 4 + 60)
            if pub.returncode != 0:
                raise SystemExit(f"synthetic publisher failed:\n{pub.stdout}\n{pub.stderr}")
            time.sleep(1.0)  # the last part closes split_grace_s after the last report
            cpu1 = cpu_s(rec.pid)
        finally:
            out = end(rec)
        match = re.search(r"sequence gaps (\d+)", out)
        with Reader(bag) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
    published = 2 * 2 * samples
    recorded = counts.get(names.JOINT_STATES, 0) + counts.get(names.EFFORT_COMMAND, 0)
    rate_match = re.search(r"\((\d+) msg/s\)", pub.stdout)
    return {
        "offered_msg_s": float(rate_match.group(1)) if rate_match else float("nan"),
        "published": published,
        "recorded": recorded,
        "lost": published - recorded,
        "gaps": int(match.group(1)) if match else -1,
        "cpu_us_per_msg": (cpu1 - cpu0) / max(recorded, 1) * 1e6,
        "cpu_share": (cpu1 - cpu0) / (2 * samples / rate + 1.0),
    }


def signal_run(storage: str, gap_s: float, samples: int = 8000) -> dict[str, object]:
    """One recorder closed by two SIGINTs `gap_s` apart while its open part holds half an iteration."""
    domain = random.randrange(100, 200)
    env = env_for(domain)
    published = 2 * samples + 2 * (samples // 2) + 1  # states + commands, and the one report
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        rec = subprocess.Popen([sys.executable, "-m", "etilc_ros.nodes.recorder", "--out", str(bag), "--storage", storage],
                               cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        pub = None
        try:
            wait_line(rec, "etilc_recorder: recording", 30.0)
            pub = subprocess.Popen([sys.executable, "-m", "etilc_ros.recording.synthetic", "--iterations", "2",
                                    "--samples", str(samples), "--rate", "2000", "--hold"], cwd=REPO, env=env,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            wait_line(pub, "holding after", 60.0)
            time.sleep(0.5)
            os.kill(rec.pid, signal.SIGINT)
            time.sleep(gap_s)
            out = end(rec, signal.SIGINT)
        finally:
            if pub is not None:
                end(pub, signal.SIGKILL)
            end(rec, signal.SIGKILL)
        with Reader(bag) as reader:
            got = sum(c.msgcount for c in reader.connections
                      if c.topic in (names.JOINT_STATES, names.EFFORT_COMMAND, names.ITERATION_REPORT))
        return {"lost": published - got, "published": published, "rc": rec.returncode, "traceback": "Traceback" in out,
                "tmp": any(p.name.endswith(".tmp") for p in bag.rglob("*"))}


def stack_run(mode: str, iterations: int) -> None:
    from etilc_ros.config import load_config
    from etilc_ros.report import read_bag, write_report

    domain = random.randrange(100, 200)
    config_path = REPO / "config" / "paper.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        start = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "etilc_ros.cli", "launch", "--config", str(config_path),
                               "--mode", mode, "--iterations", str(iterations), "--domain-id", str(domain),
                               "--record", str(bag)], cwd=REPO, env=env_for(domain), capture_output=True, text=True,
                              timeout=120 + 40 * iterations)
        wall = time.monotonic() - start
        if done.returncode != 0:
            print(f"  {mode}: etilc launch failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
            return
        config = load_config([config_path])
        data = read_bag(bag, config.shared.joint_names)
        size = sum(p.stat().st_size for p in bag.iterdir())
        t0 = time.monotonic()
        write_report([bag], Path(tmp) / "report", config=config)
        report_s = time.monotonic() - t0
        with Reader(bag) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
        print(f"  {mode}: {iterations} iterations in {wall:.1f} s, bag {size / 1e6:.1f} MB in "
              f"{len(list(bag.glob('bag_*')))} parts, {sum(counts.values())} messages; etilc report {report_s:.1f} s")
        for it in data.iterations:
            r = it.report or {}
            print(f"    k={it.k}: in the bag {it.t_cmd.size} commands, {it.t.size} states "
                  f"({it.missing_states} commanded states missing); the controller's samples {r.get('samples', '?')}, "
                  f"the sim's ticks {r.get('ticks', '?')}{'' if it.complete else ' (in progress)'}")


def realtime_run(config_path: Path, joint_names: tuple[str, ...], iterations: int, record: bool) -> dict | None:
    """One realtime `etilc launch`: its late commands and p99 latency, and with `record` what the bag got."""
    import json

    from etilc_ros.report import read_bag

    domain = random.randrange(100, 200)
    with tempfile.TemporaryDirectory() as tmp:
        bag, summary = Path(tmp) / "bag", Path(tmp) / "summary.json"
        argv = [sys.executable, "-m", "etilc_ros.cli", "launch", "--config", str(config_path), "--mode",
                "realtime", "--iterations", str(iterations), "--domain-id", str(domain), "--json", str(summary)]
        if record:
            argv += ["--record", str(bag)]
        done = subprocess.run(argv, cwd=REPO, env=env_for(domain), capture_output=True, text=True,
                              timeout=120 + 40 * iterations)
        if done.returncode != 0:
            print(f"  etilc launch failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
            return None
        loops = [it["loop"] for it in json.loads(summary.read_text())["iterations"]]
        ticks, late = sum(x["ticks"] for x in loops), sum(x["late"] for x in loops)
        row = {"late": late, "ticks": ticks, "p99": statistics.median(x["latency_p99_s"] for x in loops)}
        if record:
            data = read_bag(bag, joint_names)
            with Reader(bag) as reader:
                counts = {c.topic: c.msgcount for c in reader.connections}
                span_s = (reader.end_time - reader.start_time) * 1e-9
            expected = sum(int(it.report.get("samples", 0)) for it in data.iterations if it.report)
            commands = sum(it.t_cmd.size for it in data.iterations if it.report)
            missing_states = sum(it.missing_states for it in data.iterations if it.report)
            row.update(msg_s=sum(counts.values()) / span_s, dropped=(expected - commands) + missing_states,
                       expected=expected)
        return row


def realtime_compare(iterations: int, pairs: int) -> None:
    """The same realtime run without and with recording, `pairs` times in alternating order (so that a
    drift of the machine's load falls on both sides): late commands, and what the bag got."""
    from etilc_ros.config import load_config

    config_path = REPO / "config" / "paper.yaml"
    joint_names = load_config([config_path]).shared.joint_names
    print(f"realtime, multi-process, {iterations} iterations, without and with recording, {pairs} pairs "
          f"(load {os.getloadavg()[0]:.2f})")
    ratios, fractions = [], {False: [], True: []}
    for pair in range(pairs):
        order = (False, True) if pair % 2 == 0 else (True, False)
        rows = {}
        for record in order:
            row = realtime_run(config_path, joint_names, iterations, record)
            if row is None:
                return
            rows[record] = row
            text = (f"  pair {pair}, {'with recording   ' if record else 'without recording'}  late {row['late']} of "
                    f"{row['ticks']} = {100 * row['late'] / row['ticks']:.3f} %, latency p99 {row['p99'] * 1e3:.3f} ms")
            if record:
                text += (f"; recorded {row['msg_s']:.0f} msg/s, dropped {row['dropped']} of {2 * row['expected']} "
                         "loop messages (commanded states + commands)")
            print(text, flush=True)
        for record, row in rows.items():
            fractions[record].append(row["late"] / row["ticks"])
        ratios.append(fractions[True][-1] / max(fractions[False][-1], 1e-12))
    print(f"  median late fraction: without {100 * statistics.median(fractions[False]):.3f} %, "
          f"with {100 * statistics.median(fractions[True]):.3f} %; "
          f"median of the pairs' ratios with / without: {statistics.median(ratios):.2f} "
          f"(pairs: {', '.join(f'{r:.2f}' for r in ratios)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", type=int, nargs="+", default=[1000, 2000, 3000, 5000], help="states per second")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--stack", action="store_true", help="also record etilc launch runs")
    parser.add_argument("--stack-iterations", type=int, default=3)
    parser.add_argument("--compare-iterations", type=int, default=5,
                        help="realtime run without and with recording (0: skip)")
    parser.add_argument("--compare-pairs", type=int, default=3,
                        help="how many without/with pairs the comparison runs (median of their ratios)")
    parser.add_argument("--signal-trials", type=int, default=0,
                        help="only this: the recorder closed by a double SIGINT, N trials per storage")
    parser.add_argument("--signal-gap-ms", type=float, default=10.0, help="time between the two SIGINTs")
    args = parser.parse_args()
    if args.signal_trials:
        print(f"recorder closed by SIGINT twice, {args.signal_gap_ms:g} ms apart, open part = half an iteration "
              f"(load {os.getloadavg()[0]:.2f})")
        for storage in ("mcap", "sqlite3"):
            runs = [signal_run(storage, args.signal_gap_ms / 1e3) for _ in range(args.signal_trials)]
            lost, total = sum(r["lost"] for r in runs), sum(r["published"] for r in runs)  # type: ignore[misc]
            print(f"  {storage:8s} lost {lost} of {total} messages ({100 * lost / total:.1f} %), per trial "
                  f"{[r['lost'] for r in runs]}; exit statuses {[r['rc'] for r in runs]}, "
                  f"tracebacks {sum(bool(r['traceback']) for r in runs)}, .tmp left {sum(bool(r['tmp']) for r in runs)}",
                  flush=True)
        return  # the signal trials alone
    if args.compare_iterations:
        realtime_compare(args.compare_iterations, args.compare_pairs)

    print(f"recorder vs synthetic publisher ({args.storage}, {args.seconds:g} s per run, median of {args.repeats}; "
          f"load {os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs)")
    print(f"{'states/s':>9} {'msg/s':>7} {'lost':>7} {'lost max':>8} {'gaps':>6} {'us/msg':>7} {'CPU':>6}")
    for rate in args.rates:
        runs = [synthetic_run(rate, args.seconds, args.storage) for _ in range(args.repeats)]
        med = lambda key, runs=runs: statistics.median(r[key] for r in runs)  # noqa: E731
        print(f"{rate:>9} {med('offered_msg_s'):>7.0f} {med('lost'):>7.0f} {max(r['lost'] for r in runs):>8.0f} "
              f"{med('gaps'):>6.0f} {med('cpu_us_per_msg'):>7.1f} {med('cpu_share'):>6.1%}", flush=True)
    if args.stack:
        print("etilc launch --record")
        for mode in ("lockstep", "realtime"):
            stack_run(mode, args.stack_iterations)


if __name__ == "__main__":
    main()
