"""Errors of the learning side, importable without torch."""

from drake_mm.errors import DrakeMmError


class CheckpointError(DrakeMmError, RuntimeError):
    """A missing, unreadable or inconsistent policy / network checkpoint."""
