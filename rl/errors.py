"""Errors of the learning side, importable without torch."""


class CheckpointError(RuntimeError):
    """A missing, unreadable or inconsistent policy / network checkpoint."""
