"""A lockstep run recorded with `etilc launch --record`, read back with rosbags, and reported."""

from __future__ import annotations

import json
import math
import re
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from etilc_msgs_py import names
from tests.ros.conftest import REPO, etilc

ITERATIONS = 2
N = 5000
DT_NS = 1_000_000


def read(bag: Path) -> dict[str, list[object]]:
    out: dict[str, list[object]] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return out


def ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


@pytest.mark.parametrize("in_process", [False, True], ids=["multi-process", "in-process"])
def test_recorded_lockstep_run(tmp_path: Path, ros_env: dict[str, str], domain_id: int, in_process: bool) -> None:
    """In-process the loop's messages go by the intra-process link (etilc_ros/nodes/intra.py),
    and on DDS as well because the recorder subscribes: the bag holds every one of them."""
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    done = subprocess.run(etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations",
                                str(ITERATIONS), "--domain-id", str(domain_id), "--record", str(bag), "--json",
                                str(summary), *(["--in-process"] if in_process else [])),
                          env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    runs = json.loads(summary.read_text())["iterations"]
    topics = read(bag)

    commands = sorted(topics[names.EFFORT_COMMAND], key=lambda m: ns(m.header.stamp))  # type: ignore[attr-defined]
    # A state published again (its command was lost or late) is answered again with the same command
    first_answer: dict[int, list[float]] = {}
    for m in commands:
        assert list(m.effort) == first_answer.setdefault(ns(m.header.stamp), list(m.effort))  # type: ignore[attr-defined]
    stamps = np.array(sorted(first_answer))
    assert stamps.size == ITERATIONS * (N + 1)  # lockstep: sim time runs on between iterations
    groups = np.split(stamps, ITERATIONS)
    states = topics[names.JOINT_STATES]
    for group in groups:
        t0 = int(group[0])
        expected = [t0 + j * DT_NS for j in range(N + 1)]
        assert group.tolist() == expected  # one command per tick, stamped with its state
        window = [m for m in states if t0 <= ns(m.header.stamp) <= t0 + N * DT_NS]  # type: ignore[attr-defined]
        per_stamp = Counter(ns(m.header.stamp) for m in window)  # type: ignore[attr-defined]
        assert sorted(per_stamp) == expected  # one state per tick ...
        repeated = {s for s, c in per_stamp.items() if c > 1}
        for m in window:  # ... any repeat is the held or unanswered state published again, unchanged
            if ns(m.header.stamp) in repeated:  # type: ignore[attr-defined]
                first = next(x for x in window if ns(x.header.stamp) == ns(m.header.stamp))  # type: ignore[attr-defined]
                assert list(m.position) == list(first.position)  # type: ignore[attr-defined]
        assert all(math.isfinite(v) for m in commands for v in m.effort)  # type: ignore[attr-defined]

    reports = [{kv.key: kv.value for kv in m.values} for m in topics[names.ITERATION_REPORT]]  # type: ignore[attr-defined]
    assert [int(r["k"]) for r in reports] == [r["k"] for r in runs]
    assert [float(r["J"]) for r in reports] == [r["J"] for r in runs]

    # the motion in use, published once by the trial manager before the recorder was ready (transient local)
    (reference,) = topics[names.REFERENCE]
    assert list(reference.joint_names) == ["joint1", "joint2"] and len(reference.points) == 501  # type: ignore[attr-defined]
    assert list(reference.points[100].positions) == pytest.approx([0.8 * math.cos(1.0), 0.5 * math.cos(math.pi / 2)],  # type: ignore[attr-defined]
                                                                   abs=1e-12)

    if in_process:
        return  # the report reads the bag the same way
    out = tmp_path / "report"
    done = subprocess.run(etilc("report", str(bag), "--out", str(out)), env=ros_env, cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 5
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    table = (out / "summary.md").read_text()
    assert "q_d: from the bag's /etilc/reference, 501 samples of the reference over [0, 5] s." in table
    for run in runs:
        row = re.search(rf"^\| {run['k']} \| ([^ |]+) \|", table, flags=re.MULTILINE)
        assert row is not None and float(row.group(1)) == run["J"]


def test_recorded_lockstep_run_loses_nothing(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    """Lockstep with --record: the loop's publishers are reliable and transient-local (loop.reliable),
    so the bag holds every state and command of every iteration, the progress lines and the summary
    say so, and `etilc report` finds nothing missing (docs/recording.md, "What is lossless when")."""
    iterations, n = 3, 1000
    overlay = tmp_path / "short.yaml"
    overlay.write_text("/**:\n  ros__parameters:\n    trial:\n      period_s: 1.0\n")
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    done = subprocess.run(etilc("launch", "--config", "config/paper.yaml", "--config", str(overlay), "--mode",
                                "lockstep", "--iterations", str(iterations), "--domain-id", str(domain_id), "--record",
                                str(bag), "--json", str(summary)),
                          env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = [line for line in done.stdout.splitlines() if f"/{iterations}  J_" in line]
    assert len(lines) == iterations and all(line.endswith("bag lost 0 states, 0 commands") for line in lines), lines
    out = json.loads(summary.read_text())
    assert out["config"]["/**"]["loop.reliable"] is True
    assert [it["recorded"]["states_missing"] + it["recorded"]["commands_missing"] for it in out["iterations"]] == \
        [0] * iterations
    meta = (bag / "metadata.yaml").read_text()
    assert "etilc.sequence_gaps: '0'" in meta

    topics = read(bag)
    stamps = sorted({ns(m.header.stamp) for m in topics[names.EFFORT_COMMAND]})  # type: ignore[attr-defined]
    state_stamps = {ns(m.header.stamp) for m in topics[names.JOINT_STATES]}  # type: ignore[attr-defined]
    assert len(stamps) == iterations * (n + 1)
    for group in np.split(np.array(stamps), iterations):
        expected = [int(group[0]) + j * DT_NS for j in range(n + 1)]
        assert group.tolist() == expected  # every command ...
        assert set(expected) <= state_stamps  # ... and every state
    report = subprocess.run(etilc("report", str(bag), "--out", str(tmp_path / "report"), "--config", "config/paper.yaml",
                                  "--config", str(overlay)), env=ros_env, cwd=REPO, capture_output=True, text=True,
                            timeout=120)
    assert report.returncode == 0, report.stdout + report.stderr
    rows = [line.split() for line in report.stdout.splitlines() if line.strip()[:1].isdigit()]
    assert [r[1:] for r in rows] == [[str(n + 1), str(n + 1), str(n + 1), "0", "0", "0/0/0"]] * iterations, report.stdout
