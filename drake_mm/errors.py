"""The error every user-facing failure of drake-mm derives from (the CLI reports it as one
line with exit status 2)."""


class DrakeMmError(Exception):
    """A user error: bad input, a missing or corrupt file, an impossible request."""
