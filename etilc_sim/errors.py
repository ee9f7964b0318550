"""Errors raised by the physics core."""

from __future__ import annotations


class ModelError(ValueError):
    """A robot model was built or called with values it cannot use."""
