"""The 1 kHz loop through ROS 2, as a user starts it (`etilc launch`), against the floor of the transport.

    .venv/bin/python bench/loop.py [--iterations 20] [--lockstep-iterations 20] [--load N]
                                   [--config config/paper.yaml] [--json PATH]

- **The floor**: before every realtime run, `bench/pingpong.py`'s bare rclpy round trip (two
  processes, the stack's QoS, executor and SCHED_FIFO priority, no work) for as many ticks as
  the run has; the run's late fraction and latency are printed beside it, with the ratios.
  Targets (issue 11): late <= max(2x the floor's, 0.02 %) and latency p99 <= 1.25x the floor's.
- **realtime**, multi-process and in-process: late commands, unanswered states, the latency of
  every answered state (p50 / p99 / max; medians over the iterations), the controller's compute
  per sample beside the law's own cost in the same process (target: <= 1.2x), its resident
  memory and that of the simulator after the run and their growth per iteration, and the
  realtime J_k beside the lockstep J_k of the same seed (target: under 1 % apart).
- **lockstep**, multi-process and in-process: wall time per simulated second beside the
  offline core's, measured before and after the stack's runs (target: in-process <= 2x the
  faster of the two), and where the time goes: the offline core (law, plant, metrics), the
  controller's and the simulator's callbacks per sample measured in the nodes, and the rest
  (multi-process: transport, executor, `/clock`; in-process the loop is linked without DDS,
  etilc_ros/nodes/intra.py: the link's queue, the executor's turns, the resets).

`--load N` runs N busy processes at normal priority beside the floors and the realtime runs.
Each run gets its own ROS_DOMAIN_ID (200..232) and stays on this host; every process is ended
by PID. Quote medians and ratios: the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from pingpong import busy_processes, describe, pick_domain, ros_env, run_floor, run_lockstep_floor  # noqa: E402

from etilc_ros.config import load_config  # noqa: E402
from etilc_ros.experiment import OfflineExperiment  # noqa: E402

CONFIG = str(REPO / "config" / "paper.yaml")


def launch(config: str, mode: str, iterations: int, *, in_process: bool = False, extra: list[str] | None = None) -> dict:
    """Run `etilc launch` in a subprocess on its own domain; return its JSON summary."""
    domain = pick_domain()
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        argv = [sys.executable, "-m", "etilc_ros.cli", "launch", "--config", config, "--mode", mode,
                "--iterations", str(iterations), "--domain-id", str(domain), "--json", str(summary), *(extra or [])]
        if in_process:
            argv.append("--in-process")
        try:
            done = subprocess.run(argv, cwd=REPO, env=ros_env(domain), capture_output=True, text=True,
                                  timeout=120 + 30 * iterations)
        except subprocess.TimeoutExpired:
            raise SystemExit(f"etilc launch did not finish within {120 + 30 * iterations} s") from None
        if done.returncode not in (0, 3) or not summary.exists():
            raise SystemExit(f"etilc launch failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
        data = json.loads(summary.read_text())
        if done.returncode == 3:  # aborted (e.g. invalid iterations on a loaded machine): its figures still count
            print(f"  (this run aborted: {data.get('reason', '')}; figures of its {len(data['iterations'])} "
                  f"iterations follow)", flush=True)
        return data


def median_of(loops: list[dict], key: str) -> float:
    values = [float(loop[key]) for loop in loops if key in loop]
    return statistics.median(values) if values else float("nan")


def realtime_figures(data: dict) -> dict[str, float]:
    loops = [it["loop"] for it in data["iterations"]]
    ticks = sum(loop["ticks"] for loop in loops)
    late = sum(loop["late"] for loop in loops)
    return {
        "iterations": len(loops),
        "invalid": sum(1 for it in data["iterations"] if not it.get("valid", True)),
        "ticks": ticks,
        "late": late,
        "late_fraction": late / ticks,
        "unanswered": sum(loop.get("unanswered", 0) for loop in loops),
        "stale": sum(loop["stale"] for loop in loops),
        "watchdog": sum(loop["watchdog"] for loop in loops),
        "latency_p50_ms": median_of(loops, "latency_p50_s") * 1e3,
        "latency_p99_ms": median_of(loops, "latency_p99_s") * 1e3,
        "latency_max_ms": max(loop["latency_max_s"] for loop in loops) * 1e3,
        "compute_p50_us": median_of(loops, "compute_p50_s") * 1e6,
        "compute_p99_us": median_of(loops, "compute_p99_s") * 1e6,
        "callback_p50_us": median_of(loops, "callback_p50_s") * 1e6,
        "law_p50_us": median_of(loops, "law_p50_s") * 1e6,
        "publish_p50_us": median_of(loops, "publish_p50_s") * 1e6,
        "sim_command_p50_us": median_of(loops, "sim_command_p50_s") * 1e6,
        "sim_tick_p50_us": median_of(loops, "sim_tick_p50_s") * 1e6,
        "sim_plant_p50_us": median_of(loops, "sim_plant_p50_s") * 1e6,
    }


def memory_lines(data: dict) -> list[str]:
    """Each node's resident memory after the run and its growth per iteration (least squares
    over the iterations after the first, which still allocates the memory arrays)."""
    lines = []
    for key, name in (("controller_rss_kb", "controller"), ("sim_rss_kb", "simulator")):
        rss = [float(it["loop"][key]) for it in data["iterations"] if key in it["loop"]]
        if len(rss) < 3:
            continue
        ys = rss[1:]
        xs = list(range(len(ys)))
        mx, my = statistics.fmean(xs), statistics.fmean(ys)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        lines.append(f"{name} {rss[-1] / 1024:.1f} MiB after {len(rss)} iterations, growth {slope:+.1f} KiB per "
                     f"iteration (first {rss[0] / 1024:.1f} MiB)")
    return lines


def phase_lines(data: dict) -> tuple[list[str], bool]:
    """Where in the iteration things go wrong (issue 21: nothing of the stack may stall the loop at
    a fixed phase): per 10 ms bin of trial time over all iterations, the controller's slowest
    callback and oldest state (mean over the iterations of each bin's largest), and the bad
    samples (controller) and late samples (simulator) counted. Target, on a quiet machine: no
    bin's slowest callback or oldest state above 3x the median bin's."""
    phases = [it["phases"] for it in data["iterations"] if it.get("phases", {}).get("callback_max_s")]
    if not phases:
        return ["(no phase figures in the summary)"], False
    bin_s = phases[0]["bin_s"]
    n = min(len(p["callback_max_s"]) for p in phases)
    lines, ok = [], True
    for key, what in (("callback_max_s", "slowest controller callback"), ("age_max_s", "oldest state answered")):
        rows = [p[key][:n] for p in phases if len(p.get(key, [])) >= n]
        if not rows:
            continue
        per_bin = [statistics.fmean(r[b] for r in rows) for b in range(n)]
        median = statistics.median(per_bin)
        worst = max(range(n), key=per_bin.__getitem__)
        ratio = per_bin[worst] / median if median > 0 else float("inf")
        ok = ok and ratio <= 3.0
        top = sorted(range(n), key=per_bin.__getitem__, reverse=True)[:3]
        lines.append(f"{what} per bin (mean of {len(rows)} iterations): median bin {median * 1e6:.0f} us, worst "
                     f"{per_bin[worst] * 1e6:.0f} us at t = {worst * bin_s:.2f} s, {ratio:.2f}x the median "
                     f"(target <= 3: {verdict(ratio <= 3.0)}); next "
                     f"{', '.join(f'{b * bin_s:.2f} s {per_bin[b] * 1e6:.0f} us' for b in top[1:])}")
    for key, what in (("bad", "controller's bad samples (no state, or answered late)"),
                      ("sim_late", "simulator's late samples")):
        counts: dict[int, int] = {}
        for p in phases:
            for b, c in p.get(key, {}).items():
                counts[int(b)] = counts.get(int(b), 0) + int(c)
        total = sum(counts.values())
        top = sorted(counts, key=counts.__getitem__, reverse=True)[:5]
        where = ", ".join(f"{b * bin_s:.2f} s: {counts[b]}" for b in top) or "none"
        lines.append(f"{what}: {total} in {len(counts)} of {n} bins; most at {where}")
    return lines, ok


def valid_j(data: dict) -> dict[int, float]:
    return {int(it["k"]): float(it["J"]) for it in data["iterations"] if it.get("valid", True)}


def wall_per_sim_second(data: dict, period_s: float) -> float:
    return statistics.median(it["wall_s"] for it in data["iterations"][1:] or data["iterations"]) / period_s


def offline_figures(config: str, iterations: int) -> tuple[float, dict[int, float]]:
    """The offline core's wall time per simulated second (median over iterations) and its J_k."""
    cfg = load_config([config])
    experiment = OfflineExperiment(cfg)
    walls, js = [], {}
    for k in range(iterations):
        start = time.perf_counter()
        result = experiment.run_iteration()
        walls.append(time.perf_counter() - start)
        js[k] = result.j
    return statistics.median(walls) / cfg.shared.grid.period_s, js


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def realtime_case(config: str, iterations: int, rt_priority: str, load: int, in_process: bool,
                  floor_ticks: int) -> dict:
    where = "in-process" if in_process else "multi-process"
    print(f"realtime, {where}, {iterations} iterations, rt-priority {rt_priority}, load {load}", flush=True)
    with busy_processes(load):
        floor = run_floor(floor_ticks, int(rt_priority))
        print(f"  floor (bare ping-pong)  {describe(floor)}", flush=True)
        data = launch(config, "realtime", iterations, in_process=in_process, extra=["--rt-priority", rt_priority])
    rt = realtime_figures(data)
    floor_late = floor["late"] / max(floor["ticks"], 1)
    late_target = max(2.0 * floor_late, 0.0002)
    p99_target = 1.25 * float(floor["latency_p99_s"]) * 1e3
    print(f"  etilc realtime          late {rt['late']} of {rt['ticks']} = {100 * rt['late_fraction']:.3f} %, "
          f"unanswered {rt['unanswered']}, latency p50 {rt['latency_p50_ms']:.3f} ms, p99 {rt['latency_p99_ms']:.3f} ms, "
          f"max {rt['latency_max_ms']:.3f} ms (medians over iterations); stale {rt['stale']}, "
          f"watchdog {rt['watchdog']}, invalid iterations {rt['invalid']}")
    late_ratio = rt["late_fraction"] / floor_late if floor_late else float("inf")
    print(f"  ratio to the floor      late {late_ratio:.2f}x (target: <= {100 * late_target:.3f} %: "
          f"{verdict(rt['late_fraction'] <= late_target)}), "
          f"p50 {rt['latency_p50_ms'] / (float(floor['latency_p50_s']) * 1e3):.2f}x, "
          f"p99 {rt['latency_p99_ms'] / (float(floor['latency_p99_s']) * 1e3):.2f}x "
          f"(target <= 1.25x = {p99_target:.3f} ms: {verdict(rt['latency_p99_ms'] <= p99_target)})")
    ratio = rt["compute_p50_us"] / rt["law_p50_us"]
    print(f"  controller per sample   compute (state in -> command ready to publish) p50 {rt['compute_p50_us']:.1f} us, "
          f"p99 {rt['compute_p99_us']:.1f} us; law alone p50 {rt['law_p50_us']:.1f} us; compute / law {ratio:.2f} "
          f"(target <= 1.2: {verdict(ratio <= 1.2)}); publish p50 {rt['publish_p50_us']:.1f} us; whole callback "
          f"p50 {rt['callback_p50_us']:.1f} us")
    print(f"  simulator per sample    command callback p50 {rt['sim_command_p50_us']:.1f} us (the plant in it, "
          f"integrated on arrival: {rt['sim_plant_p50_us']:.1f} us); tick (publish) p50 {rt['sim_tick_p50_us']:.1f} us")
    for line in memory_lines(data):
        print(f"  memory                  {line}")
    for line in phase_lines(data)[0]:
        print(f"  phase (10 ms bins)      {line}")
    return {"floor": floor, "realtime": rt, "data": data}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=CONFIG, help="parameter file (default config/paper.yaml)")
    parser.add_argument("--iterations", type=int, default=20, help="realtime iterations (default 20)")
    parser.add_argument("--lockstep-iterations", type=int, default=20, help="lockstep iterations (default 20)")
    parser.add_argument("--rt-priority", default="40", help="passed to etilc launch and the floor (0: normal)")
    parser.add_argument("--load", type=int, default=0, help="busy processes at normal priority beside the realtime runs")
    parser.add_argument("--floor-ticks", type=int, help="round trips of each floor (default: as many as the run's ticks)")
    parser.add_argument("--only", choices=("realtime", "lockstep", "multi-process", "in-process"), action="append",
                        help="run only these parts (repeatable)")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args()
    cfg = load_config([args.config])
    period = cfg.shared.grid.period_s
    floor_ticks = args.floor_ticks or args.iterations * cfg.shared.grid.n_ticks
    only = set(args.only or ())
    wants = {part: not only or part in only or (part in ("multi-process", "in-process") and "realtime" in only)
             for part in ("multi-process", "in-process", "lockstep")}
    print(f"bench/loop.py {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, config {Path(args.config).name}", flush=True)
    out: dict[str, object] = {"date": time.strftime("%Y-%m-%d %H:%M"), "load": args.load, "config": args.config}

    realtime_js: dict[str, dict[int, float]] = {}
    for in_process in (False, True):
        where = "in-process" if in_process else "multi-process"
        if not wants[where]:
            continue
        case = realtime_case(args.config, args.iterations, args.rt_priority, args.load, in_process, floor_ticks)
        realtime_js[where] = valid_j(case.pop("data"))
        out[f"realtime_{where}"] = case

    if wants["lockstep"] or realtime_js:
        n = max(args.lockstep_iterations, args.iterations if realtime_js else 0)
        print(f"lockstep, {n} iterations each ...", flush=True)
        # The offline core before and after the stack's runs (the machine's speed drifts): the
        # ratio is taken against the faster of the two, which is the harder yardstick.
        offline_before, offline_js = offline_figures(args.config, n)
        multi = launch(args.config, "lockstep", n)
        single = launch(args.config, "lockstep", n, in_process=True)
        offline_after, _ = offline_figures(args.config, n)
        offline = min(offline_before, offline_after)
        walls = {"multi-process": wall_per_sim_second(multi, period), "in-process": wall_per_sim_second(single, period),
                 "offline core": offline}
        for name, value in walls.items():
            print(f"  {name:<14} {value:7.3f} s wall per simulated s = {1 / value:6.2f}x real time")
        print(f"  (offline core before the stack's runs {offline_before:.3f} s, after them {offline_after:.3f} s: "
              f"the faster is the yardstick)")
        ratio = walls["in-process"] / offline
        print(f"  in-process / offline wall {ratio:.2f} (target <= 2: {verdict(ratio <= 2.0)}); "
              f"multi-process / offline {walls['multi-process'] / offline:.2f}")
        ticks = cfg.shared.grid.n_samples
        core = offline * period / ticks * 1e6
        floors = {where: run_lockstep_floor(10000, True, where == "in-process")["us_per_round_trip"]
                  for where in ("in-process", "multi-process")}
        split = {}
        for where, data in (("in-process", single), ("multi-process", multi)):
            loops = [it["loop"] for it in data["iterations"]]
            total = walls[where] * period / ticks * 1e6
            us = {key: median_of(loops, f"{key}_p50_s") * 1e6 for key in ("compute", "law", "callback", "sim_plant",
                                                                           "sim_command")}
            split[where] = {"total": total, "floor": floors[where], "controller_compute": us["compute"],
                            "law": us["law"], "plant": us["sim_plant"], "controller_callback": us["callback"],
                            "sim_command": us["sim_command"]}
            if where == "in-process":
                # linked (etilc_ros/nodes/intra.py): no transport in the loop; the two callbacks run back to back
                rest = total - us["callback"] - us["sim_command"]
                print(f"  split, in-process (linked), us per sample: total {total:.1f} = controller callback "
                      f"{us['callback']:.1f} (compute {us['compute']:.1f}, of it the law {us['law']:.1f}; then the "
                      f"bookkeeping) + simulator command callback {us['sim_command']:.1f} (the plant "
                      f"{us['sim_plant']:.1f}, the state's bytes, the loop statistics) + the rest {rest:.1f} (the link's "
                      f"queue, the executor's turns, the resets and reports between iterations); offline core "
                      f"{core:.1f} (law, plant, metrics); over DDS the bare round trip alone would be "
                      f"{floors[where]:.1f}")
                continue
            work = us["compute"] + us["sim_plant"]
            print(f"  split, {where}, us per sample: total {total:.1f} = floor (bare lockstep round trip with /clock, "
                  f"bench/pingpong.py --lockstep --clock) {floors[where]:.1f} + controller compute "
                  f"{us['compute']:.1f} (law {us['law']:.1f}) + plant {us['sim_plant']:.1f} + the rest "
                  f"{total - floors[where] - work:.1f} (conversions, bookkeeping after publish, resets); offline core "
                  f"{core:.1f}")
        for where, data in (("in-process", single), ("multi-process", multi)):
            loops = [it["loop"] for it in data["iterations"]]
            c, law = median_of(loops, "compute_p50_s"), median_of(loops, "law_p50_s")
            print(f"  controller, lockstep {where}: compute p50 {c * 1e6:.1f} us, law alone {law * 1e6:.1f} us, "
                  f"compute / law {c / law:.2f} (target <= 1.2: {verdict(c / law <= 1.2)})")
        lock_js = valid_j(single)
        exact = all(abs(lock_js[k] - offline_js[k]) <= 1e-9 for k in lock_js if k in offline_js)
        print(f"  lockstep J_k equal to offline to 1e-9: {exact}")
        out["lockstep"] = {"walls": walls, "split_us": split, "offline_core_us": core}
        for where, js in realtime_js.items():
            print(f"  realtime ({where}) J_k beside lockstep J_k, same seed:")
            worst = 0.0
            for k in sorted(js):
                if k not in lock_js:
                    continue
                rel = abs(js[k] - lock_js[k]) / lock_js[k]
                worst = max(worst, rel)
                print(f"    J_{k:<3} realtime {js[k]:.6f}  lockstep {lock_js[k]:.6f}  difference {100 * rel:.3f} %")
            print(f"    largest difference {100 * worst:.3f} % (target < 1 %: {verdict(worst < 0.01)})")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
