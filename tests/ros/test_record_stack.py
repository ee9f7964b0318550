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
    for run in runs:
        row = re.search(rf"^\| {run['k']} \| ([^ |]+) \|", table, flags=re.MULTILINE)
        assert row is not None and float(row.group(1)) == run["J"]
