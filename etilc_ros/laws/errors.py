"""Errors raised by the learning laws."""

from __future__ import annotations


class LawError(ValueError):
    """A learning law was configured or driven with values it cannot use."""


class MemoryFormatError(LawError):
    """A saved iteration memory does not fit the law that tries to load it."""
