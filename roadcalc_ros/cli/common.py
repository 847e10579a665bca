"""Shared pieces of the ``roadcalc`` subcommands."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

PROG = "roadcalc"


class UsageError(ValueError):
    """A user's mistake on the command line (reported in one line, exit status 2)."""


def user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input, not a bug: one line on stderr and exit status 2."""
    from roadcalc_ros.io.bags import BagError
    from roadcalc_ros.io.config import ConfigError
    return (UsageError, BagError, ConfigError, ValueError, FileNotFoundError, FileExistsError,
            NotADirectoryError, PermissionError)


def tmp_dir(out: Path) -> Path:
    """A hidden temporary directory next to ``out`` (same file system: the finished output is
    moved into place by a rename)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))


def move_into_place(tmp_bag: Path, out: Path, overwrite: bool) -> None:
    """Replace ``out`` by the finished bag (only bag directories are replaced)."""
    if out.exists():
        if not overwrite:
            raise UsageError(f"{out}: output exists (use --overwrite to replace it)")
        if not out.is_dir() or any(p.is_dir() for p in out.iterdir()):
            raise UsageError(f"{out}: exists and is not a bag directory; not replaced")
        shutil.rmtree(out)
    tmp_bag.rename(out)      # written as <tmp>/<out.name>: file names match the directory
