"""LAPACK's Cholesky solve, imported at its first use.

`scipy.linalg` takes about 0.3 s to import, and every node process, the launcher and the
command line would pay for it at start-up although a run of the paper's two-link arm never
solves more than a 2x2 system (by Cramer's rule).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable


@lru_cache(maxsize=None)
def dposv() -> Callable:
    """`scipy.linalg.lapack.dposv`: `(A, b) -> (c, x, info)` for a symmetric positive definite A."""
    from scipy.linalg.lapack import dposv as solve

    return solve
