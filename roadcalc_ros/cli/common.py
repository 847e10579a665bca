"""Shared pieces of the ``roadcalc`` subcommands."""
from __future__ import annotations

# defined in io (shared with roadcalc_ros.campaign); the names are kept here for the subcommands
from roadcalc_ros.io.errors import UsageError  # noqa: F401
from roadcalc_ros.io.offline import move_into_place, tmp_dir  # noqa: F401

PROG = "roadcalc"


def user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input, not a bug: one line on stderr and exit status 2."""
    from roadcalc_ros.io.bags import BagError
    from roadcalc_ros.io.config import ConfigError
    return (UsageError, BagError, ConfigError, ValueError, FileNotFoundError, FileExistsError,
            NotADirectoryError, PermissionError)

