"""The ``roadcalc`` command (DESIGN.md, Command line).

Each subcommand is a module of this package with ``register(subparsers)`` (cheap: argparse only)
and a ``run(args) -> int``. Exit status 0 on success, 1 when a run fails, 2 on bad input with one
line saying what and where (no traceback for a user's mistake).
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from roadcalc_ros.cli.common import PROG, UsageError, user_errors  # noqa: F401

#: order of the subcommands in the help text; every module here with a ``register`` is one
ORDER = ("measure", "invert", "simulate", "compare", "study", "run", "replay",
         "import_", "export", "campaign", "repair")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``roadcalc`` parser.  ``command``: the subcommand about to run - only its module is
    imported (a module ``x_y`` registers the command ``x-y``, ``import_`` -> ``import``), so
    that a command's start-up does not import the other twelve; every module when the command
    is not found that way (or for ``None``: the help lists them all)."""
    ap = argparse.ArgumentParser(prog=PROG, description="Virtual road profiles from measured "
                                 "spindle loads (Burger 2013): measurement replay, inversion, "
                                 "simulation of vehicle variants.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = [m.name for m in pkgutil.iter_modules(__path__) if m.name not in ("common", "__main__")]
    names.sort(key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n))
    first = [n for n in names if command is not None and n.rstrip("_").replace("_", "-") == command]
    for name in first + [n for n in names if n not in first]:
        module = importlib.import_module(f"{__name__}.{name}")
        if hasattr(module, "register"):
            module.register(sub)
        if command is not None and command in sub.choices:
            break
    return ap


class Terminated(KeyboardInterrupt):
    """SIGTERM in an offline command (``timeout``, systemd, docker): unwinds like Ctrl-C, so
    temporaries are removed and nothing half-written is left; exit status 143."""


def _in_import(frame) -> bool:
    """Is the main thread inside the import machinery (a module executing, or importlib's own
    code such as a module lock's weakref callback)?"""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _on_signal(signum, frame):
    """SIGTERM / SIGINT in an offline command: raise :class:`Terminated` / KeyboardInterrupt,
    but never inside the import machinery. There an exception can be swallowed (a module lock's
    weakref callback ignores it) and can leave the global import lock held, which deadlocks a
    thread that imports at the same time (the kernel loader, ``io.offline.preload_kernels``).
    So the signal is re-checked every 20 ms (SIGALRM) until the main thread is out of it."""
    import signal

    global _deferred
    if _in_import(frame):
        _deferred = signum
        signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, 0.02)
        return
    _deferred = None     # delivered: a later alarm must not raise it a second time
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


_deferred = None


def _on_alarm(signum, frame):
    if _deferred is not None:
        _on_signal(_deferred, frame)


def main(argv=None) -> int:
    import signal

    from roadcalc_ros.lazy_numpy import defer
    defer()          # numpy's unused submodules lazy (issue 12: ~0.1 s of start-up)

    words = sys.argv[1:] if argv is None else list(argv)
    command = words[0] if words and not words[0].startswith("-") else None
    args = build_parser(command).parse_args(argv)
    # the node commands (run, replay) handle SIGINT/SIGTERM themselves (nodes.entry.StopSignals)
    if threading_main():
        old_alrm = signal.getsignal(signal.SIGALRM)
        old_term = signal.signal(signal.SIGTERM, _on_signal)
        old_int = signal.signal(signal.SIGINT, _on_signal)
    try:
        status = args.func(args)
    except user_errors() as exc:
        text = " ".join(str(exc).split())      # one line, whatever the message holds
        print(f"{PROG} {args.command}: error: {text}", file=sys.stderr)
        status = 2
    except Terminated:
        print(f"{PROG} {args.command}: terminated (SIGTERM); nothing written", file=sys.stderr)
        status = 143
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        status = 130
    except BrokenPipeError:  # e.g. `roadcalc compare ... | head`: the reader went away
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        status = 0
    except OSError as exc:   # disk full, read-only file system, I/O error: a failed run
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{PROG} {args.command}: error: {exc.strerror or exc}{where} (nothing written)",
              file=sys.stderr)
        status = 1
    finally:
        if threading_main():
            # no deferred signal may be raised after this point (outside the handlers above,
            # a KeyboardInterrupt would end the process by SIGINT, status -2, not 130): the
            # deferred signal forgotten, the re-check alarm off, its handler restored
            global _deferred
            _deferred = None
            signal.setitimer(signal.ITIMER_REAL, 0)
            if old_alrm is not None:
                signal.signal(signal.SIGALRM, old_alrm)
            signal.signal(signal.SIGTERM, old_term)
            signal.signal(signal.SIGINT, old_int)
    if argv is None and (args.command in ("run", "replay") or status in (130, 143)):
        # rclpy/pybind11 objects destroyed by the interpreter's teardown can raise after an
        # interrupt, and a SIGINT still on its way when the teardown has reset the handlers
        # would end the process with -2 instead of 130 (seen in CI): the outputs are final
        # (temporaries removed above), so leave without the teardown
        if status in (130, 143):
            # an interrupt between an output's creation and its ``with`` left its temporary
            from roadcalc_ros.io.outputs import discard_uncommitted
            discard_uncommitted()
        exit_hard(status)
    return status


def exit_hard(status: int) -> None:
    """Flush and leave without the interpreter's teardown (``os._exit``); used by the
    executables and the commands (rclpy-free, so an offline command can use it)."""
    import os
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(status)


def threading_main() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()

if __name__ == "__main__":
    sys.exit(main())
