"""IterationMemory: save/load round trip, resuming a law, and the checks on what is loaded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config, make_law
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import LAW_NAMES, IterationMemory, LawError, MemoryFormatError

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "config" / "paper.yaml"
SHORT = {"/**": {"trial.period_s": 1.0}}  # t_eps = 0.6 < T = 1: quick, still past t_eps


def short_config(**extra: dict):
    overrides = {k: dict(v) for k, v in SHORT.items()}
    for name, values in extra.items():
        overrides.setdefault(name, {}).update(values)
    return load_config([PAPER, REPO / "config" / "disturbed.yaml"], overrides)


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    memory = IterationMemory(
        law="etilc", n_samples=11, signals={"theta": rng.normal(size=(11, 3)), "eta": rng.normal(size=(11, 4))},
        iteration=7,
    )
    path = memory.save(tmp_path / "sub" / "memory.npz")
    assert path == tmp_path / "sub" / "memory.npz" and path.is_file()
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind
    loaded = IterationMemory.load(path)
    assert (loaded.law, loaded.n_samples, loaded.iteration) == ("etilc", 11, 7)
    assert sorted(loaded.signals) == ["eta", "theta"]
    for name, values in memory.signals.items():
        np.testing.assert_array_equal(loaded.signals[name], values)


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "memory.npz"
    IterationMemory(law="ptype", n_samples=2, signals={"tau": np.zeros((2, 2))}, iteration=1).save(path)
    IterationMemory(law="ptype", n_samples=2, signals={"tau": np.ones((2, 2))}, iteration=2).save(path)
    loaded = IterationMemory.load(path)
    assert loaded.iteration == 2
    np.testing.assert_array_equal(loaded.signals["tau"], np.ones((2, 2)))


@pytest.mark.parametrize("law", LAW_NAMES)
def test_resumed_law_continues_identically(tmp_path: Path, law: str) -> None:
    """2 iterations, save, a new law object loads the file: iteration 2 is the uninterrupted one."""
    config = short_config()
    uninterrupted = OfflineExperiment(config, law=law)
    results = uninterrupted.run(3)

    first = OfflineExperiment(config, law=law)
    first.run(2)
    path = first.law.memory.save(tmp_path / f"{law}.npz")

    resumed = OfflineExperiment(config, law=law)
    assert resumed.law.iteration == 0
    resumed.law.load_memory(IterationMemory.load(path))
    assert resumed.law.iteration == 2
    third = resumed.run_iteration()
    assert third.k == 2
    assert third.j == pytest.approx(results[2].j, rel=1e-12, abs=0)
    assert third.max_abs_tau == pytest.approx(results[2].max_abs_tau, rel=1e-12, abs=0)
    for name, values in uninterrupted.law.memory.signals.items():
        np.testing.assert_allclose(resumed.law.memory.signals[name], values, rtol=1e-12, atol=1e-15)


def test_a_fresh_law_differs_from_a_resumed_one(tmp_path: Path) -> None:
    """The resume test can fail: without the memory, iteration 2 is not the same."""
    config = short_config()
    learned = OfflineExperiment(config, law="etilc")
    j = [r.j for r in learned.run(3)]
    fresh = OfflineExperiment(config, law="etilc")
    # same initial state as iteration 2, but nothing learned
    fresh.law.load_memory(IterationMemory(law="etilc", n_samples=fresh.law.grid.n_samples,
                                          signals={k: np.zeros_like(v) for k, v in fresh.law.memory.signals.items()},
                                          iteration=2))
    assert abs(fresh.run_iteration().j - j[2]) > 1e-6


def memory_of(law: str, config=None) -> IterationMemory:
    config = config or short_config()
    return make_law(config.controller, config.shared, law).memory


def test_wrong_law_is_rejected() -> None:
    config = short_config()
    law = make_law(config.controller, config.shared, "etilc")
    with pytest.raises(MemoryFormatError, match=r"memory is for law 'robust', not 'etilc'"):
        law.load_memory(memory_of("robust"))


def test_wrong_shape_is_rejected() -> None:
    config = short_config()
    law = make_law(config.controller, config.shared, "etilc")
    other_grid = memory_of("etilc", short_config(**{"/**": {"trial.period_s": 2.0}}))
    with pytest.raises(MemoryFormatError, match=r"memory signal 'theta' has shape \(2001, 3\), expected \(1001, 3\)"):
        law.load_memory(other_grid)


def test_missing_signal_is_rejected() -> None:
    config = short_config()
    law = make_law(config.controller, config.shared, "robust")
    memory = memory_of("robust")
    del memory.signals["d_hat"]
    with pytest.raises(MemoryFormatError, match=r"memory for 'robust' lacks signal 'd_hat'"):
        law.load_memory(memory)


def test_wrong_law_from_file_is_rejected(tmp_path: Path) -> None:
    path = memory_of("ptype").save(tmp_path / "ptype.npz")
    config = short_config()
    law = make_law(config.controller, config.shared, "rectified")
    with pytest.raises(MemoryFormatError, match=r"memory is for law 'ptype', not 'rectified'"):
        law.load_memory(IterationMemory.load(path))


def test_not_a_memory_file(tmp_path: Path) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(b"not a zip file")
    with pytest.raises(MemoryFormatError, match=r"junk\.npz: not an iteration memory"):
        IterationMemory.load(path)


def test_npz_without_header(tmp_path: Path) -> None:
    path = tmp_path / "plain.npz"
    np.savez(path, theta=np.zeros((3, 3)))
    with pytest.raises(MemoryFormatError, match=r"plain\.npz: not an iteration memory \(an \.npz archive without __law__"):
        IterationMemory.load(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MemoryFormatError, match=r"absent\.npz: not an iteration memory"):
        IterationMemory.load(tmp_path / "absent.npz")


def test_load_during_an_iteration_is_rejected() -> None:
    config = short_config()
    law = make_law(config.controller, config.shared, "etilc")
    law.start_iteration(np.array([1.0, 0.8]), np.zeros(2))
    with pytest.raises(LawError, match=r"cannot load a memory during an iteration"):
        law.load_memory(memory_of("etilc"))


def _saved_memory(tmp_path: Path) -> bytes:
    rng = np.random.default_rng(1)
    memory = IterationMemory(law="etilc", n_samples=7, signals={"theta": rng.normal(size=(7, 3)),
                                                                 "eta": rng.normal(size=(7, 4))}, iteration=3)
    return memory.save(tmp_path / "good.npz").read_bytes()


def test_every_truncation_is_one_line_error(tmp_path: Path) -> None:
    """A checkpoint cut at any byte (a full disk, a copy interrupted): MemoryFormatError, one line."""
    data = _saved_memory(tmp_path)
    path = tmp_path / "cut.npz"
    for n in range(len(data)):
        path.write_bytes(data[:n])
        with pytest.raises(MemoryFormatError) as err:
            IterationMemory.load(path)
        text = str(err.value)
        assert "\n" not in text and text.startswith(f"{path}: not an iteration memory ("), (n, text)
        assert err.value.__cause__ is None and err.value.__suppress_context__  # no chained traceback
    path.write_bytes(data)
    assert IterationMemory.load(path).iteration == 3


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "truncated or not written by etilc: No data left in file"),
        (b"garbage " * 20, "truncated or not written by etilc: not an .npz archive"),
        (b"\x80\x04\x95" + bytes(40), "truncated or not written by etilc: not an .npz archive"),  # a pickle
    ],
)
def test_garbage_is_one_line_error(tmp_path: Path, content: bytes, why: str) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(content)
    with pytest.raises(MemoryFormatError) as err:
        IterationMemory.load(path)
    assert str(err.value) == f"{path}: not an iteration memory ({why})"


def test_damaged_bytes_never_escape_as_another_exception(tmp_path: Path) -> None:
    """Single damaged bytes anywhere: either the memory loads (a byte the format ignores) or the error is ours."""
    data = _saved_memory(tmp_path)
    path = tmp_path / "damaged.npz"
    refused = 0
    rng = np.random.default_rng(7)
    for i in rng.choice(len(data), size=min(len(data), 400), replace=False):
        damaged = bytearray(data)
        damaged[int(i)] ^= 0xFF
        path.write_bytes(bytes(damaged))
        try:
            IterationMemory.load(path)
        except MemoryFormatError as err:
            assert "\n" not in str(err)
            refused += 1
    assert refused > 0


def test_a_bare_npy_and_a_directory(tmp_path: Path) -> None:
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(MemoryFormatError, match=r"one\.npy: not an iteration memory \(a single \.npy array"):
        IterationMemory.load(tmp_path / "one.npy")
    with pytest.raises(MemoryFormatError, match=r"not an iteration memory \(cannot read it: Is a directory\)"):
        IterationMemory.load(tmp_path)
