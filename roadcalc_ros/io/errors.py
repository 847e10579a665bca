"""Errors that mean a user's mistake (shared by io, the campaign package and the command line)."""


class UsageError(ValueError):
    """A user's mistake on the command line (reported in one line, exit status 2)."""
