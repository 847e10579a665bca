"""Output paths of every command and node that writes: input protection and atomic outputs.

Input protection (:func:`check_output`): an output that is, lies inside or contains one of the
command's inputs is refused, with or without ``--overwrite`` (paths compared after resolving
symlinks and ``..``). ``--overwrite`` replaces only what a roadcalc command could have written:
a rosbag2 bag directory, a roadcalc output directory (marked by :data:`MARKER`, e.g. a study),
an empty directory or a regular file; anything else (a directory of someone's files) is refused.

Atomic outputs (:class:`AtomicOutput`): the output is written as ``<parent>/.<name>.<pid>.<rand>.tmp/<name>``
(beside the target: same filesystem, so the final rename is atomic) and renamed into place on
success. The temporary holds a lock file, locked (``flock``) for the writer's lifetime: a
temporary whose lock is free belongs to a dead process (SIGKILL, power loss). The next output to
the same target removes such stale temporaries and says so; the temporary of a killed
*recording* (:data:`RECORDING`) is kept instead, since ``roadcalc repair`` recovers its samples.
After SIGKILL there is therefore nothing at the target (the old output, if any, untouched).
"""
from __future__ import annotations

import errno
import fcntl
import os
import shutil
import sys
import tempfile
import weakref
from pathlib import Path
from typing import Iterable

__all__ = ["MARKER", "RECORDING", "AtomicOutput", "OutputError", "check_output", "is_bag_dir",
           "replaceable", "resolve", "stale_temporaries"]

#: file in a roadcalc output directory (not a bag), e.g. ``roadcalc study -o DIR``
MARKER = ".roadcalc_output"
#: file in the temporary of a recording (recorder_node): kept after a crash for ``roadcalc repair``
RECORDING = ".recording"
_LOCK = ".lock"
_BAG_SUFFIXES = {".mcap", ".db3", ".zstd", ".yaml"}


class OutputError(ValueError):
    """An output path that must not be written (input protection, not replaceable): exit 2."""


def resolve(path) -> Path:
    """Absolute path with symlinks and ``..`` resolved (also for paths that do not exist)."""
    return Path(os.path.realpath(os.path.abspath(os.path.expanduser(os.fspath(path)))))


def is_bag_dir(path) -> bool:
    """A rosbag2 directory: ``metadata.yaml`` and storage files, nothing else."""
    p = Path(path)
    try:
        entries = list(p.iterdir())
    except OSError:
        return False
    return ((p / "metadata.yaml").is_file()
            and all(e.is_file() and not e.is_symlink() and e.suffix in _BAG_SUFFIXES for e in entries))


def replaceable(path) -> bool:
    """What ``--overwrite`` may replace: a bag, a roadcalc output directory, an empty directory
    or a regular file (not a symlink, not a directory of other files)."""
    p = Path(path)
    if p.is_symlink():
        return False
    if p.is_file():
        return True
    if not p.is_dir():
        return False
    try:
        entries = list(p.iterdir())
    except OSError:
        return False
    return not entries or is_bag_dir(p) or (p / MARKER).is_file()


def check_output(output, inputs: Iterable = (), *, overwrite: bool = False,
                 option: str = "-o") -> Path:
    """Refuse an output that is, lies inside or contains an input (always), or that exists
    (without ``overwrite``) or is not :func:`replaceable`; returns ``Path(output)``."""
    if output is None or str(output) == "":
        raise OutputError(f"{option}: empty output path")
    out = Path(output)
    r_out = resolve(out)
    for inp in inputs:
        if inp is None or str(inp) == "":
            continue
        r_in = resolve(inp)
        if r_out == r_in:
            raise OutputError(f"{out}: the output is the input {inp}; a command never "
                              f"overwrites its input (choose another {option})")
        if r_in in r_out.parents:
            raise OutputError(f"{out}: the output lies inside the input {inp}; choose another "
                              f"{option}")
        if r_out in r_in.parents:
            raise OutputError(f"{out}: the output contains the input {inp}; replacing it would "
                              f"delete the input (choose another {option})")
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise OutputError(f"{out}: output exists (use --overwrite to replace it)")
        if not replaceable(out):
            raise OutputError(f"{out}: exists and is not a bag, a roadcalc output directory or a "
                              f"regular file; not replaced (remove it yourself or choose another "
                              f"{option})")
    return out


def _temp_prefix(name: str) -> str:
    return f".{name}."


def _lock_free(tmp: Path) -> bool:
    """True when no live process holds the temporary's lock."""
    lock = tmp / _LOCK
    try:
        fd = os.open(lock, os.O_RDWR)
    except FileNotFoundError:
        return True                      # a temporary without lock: created and never locked
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    finally:
        os.close(fd)
    return True


def stale_temporaries(target) -> list[Path]:
    """Temporaries of ``target`` left by dead processes (lock free)."""
    target = Path(target)
    parent = target.parent if str(target.parent) else Path(".")
    try:
        cands = [p for p in parent.iterdir() if p.name.startswith(_temp_prefix(target.name))
                 and p.name.endswith(".tmp") and p.is_dir() and not p.is_symlink()]
    except OSError:
        return []
    return [p for p in cands if _lock_free(p)]


def clean_stale(target, *, say=None) -> list[str]:
    """Remove stale temporaries of ``target`` (keep a recording's, for repair); lines reported."""
    say = say or (lambda line: print(line, file=sys.stderr))
    lines = []
    for tmp in stale_temporaries(target):
        if (tmp / RECORDING).exists():
            line = (f"roadcalc: {tmp}: temporary of a recording that did not finish (killed?); "
                    f"kept: recover its samples with `roadcalc repair {tmp / Path(target).name} "
                    f"-o OUT`")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
            line = f"roadcalc: removed {tmp}: temporary output of a run that did not finish (killed?)"
        lines.append(line)
        say(line)
    return lines


#: the AtomicOutputs of this process whose temporaries may exist (see discard_uncommitted)
_LIVE: "weakref.WeakSet[AtomicOutput]" = weakref.WeakSet()


class _signals_held:
    """SIGINT and SIGTERM held back (pthread_sigmask) in the main thread while the block runs;
    delivered after it."""

    def __enter__(self):
        import signal
        import threading

        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        return self

    def __exit__(self, *exc) -> bool:
        if self.old is not None:
            import signal
            signal.pthread_sigmask(signal.SIG_SETMASK, self.old)
        return False


def discard_uncommitted() -> None:
    """Remove the temporaries of this process's outputs that were not committed (recordings,
    kept for repair, excepted): an interrupted command calls it before it leaves by os._exit."""
    for o in list(_LIVE):
        if not o.committed and not o.recording:
            o.discard()


class AtomicOutput:
    """Write an output under a locked hidden temporary beside ``target``; :meth:`commit` renames
    it into place (replacing an existing ``target`` only with ``overwrite``, see
    :func:`replaceable`). Leaving a ``with`` block without commit removes the temporary.

    ``path`` is where to write (``<tmp>/<target name>``: a bag's file names then match).
    ``recording=True`` marks the temporary as a recording's, kept after a crash for repair.
    """

    def __init__(self, target, *, overwrite: bool = False, recording: bool = False, say=None):
        self.target = Path(target)
        self.overwrite = overwrite
        parent = self.target.parent if str(self.target.parent) else Path(".")
        parent.mkdir(parents=True, exist_ok=True)
        clean_stale(self.target, say=say)
        self.committed = False
        self.recording = recording
        # the temporary is known (_LIVE) as soon as it exists: SIGINT/SIGTERM held meanwhile, so
        # an interrupt between its creation and the caller's ``with`` cannot leave it behind
        # (:func:`discard_uncommitted`, called by an interrupted command before it leaves)
        with _signals_held():
            self.tmp = Path(tempfile.mkdtemp(prefix=f"{_temp_prefix(self.target.name)}{os.getpid()}.",
                                             suffix=".tmp", dir=parent))
            _LIVE.add(self)
        try:
            self._fd = os.open(self.tmp / _LOCK, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if recording:
                (self.tmp / RECORDING).write_text(f"{self.target}\n")
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        self.path = self.tmp / self.target.name

    def __enter__(self) -> "AtomicOutput":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.discard()
        return False

    def commit(self) -> Path:
        """Move the finished output into place (atomic rename; an existing target is moved
        aside first and removed after)."""
        t = self.target
        old = None
        if t.exists() or t.is_symlink():
            if not self.overwrite:
                raise OutputError(f"{t}: output exists (use --overwrite to replace it)")
            if not replaceable(t):
                raise OutputError(f"{t}: exists and is not a bag, a roadcalc output directory or "
                                  f"a regular file; not replaced")
            if t.is_dir():
                old = self.tmp / ".old"
                os.rename(t, old)
        os.replace(self.path, t)
        self.committed = True
        self.discard()
        return t

    def discard(self) -> None:
        """Remove the temporary (after commit: what is left of it). Idempotent."""
        if getattr(self, "_fd", None) is not None:
            os.close(self._fd)
            self._fd = None
        shutil.rmtree(self.tmp, ignore_errors=True)


def no_space(exc: BaseException) -> bool:
    """True for disk full / quota errors (reported as a failed run, exit 1)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


def config_inputs(vehicle=None, surrogate=None, *others) -> list[Path]:
    """The files a vehicle name or path and a surrogate/tire YAML stand for (inputs to protect);
    names that do not resolve are skipped (the loader reports them)."""
    from roadcalc_ros.io.config import ConfigError, _resolve_named, config_dir

    files: list[Path] = []
    if vehicle:
        try:
            files.append(_resolve_named(str(vehicle), config_dir() / "vehicles", "vehicle"))
        except ConfigError:
            pass
    for f in (surrogate, *others):
        if f:
            files.append(Path(f))
    return files
