"""Errors of the vectorized trials."""

from __future__ import annotations


class BatchError(ValueError):
    """Trials that cannot share one vectorized pass, or a law without a vectorized form."""
