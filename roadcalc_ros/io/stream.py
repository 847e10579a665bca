"""Window streams (DESIGN.md "Live topics"): sequencing by ``first_sample`` and validation.

No ROS here: the nodes turn messages into :class:`Window` objects and feed them to a
:class:`StreamTracker`, which says whether a window continues its stream, leaves a gap, or
repeats samples. Nothing is ever bridged silently: the caller reports what the tracker says.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from roadcalc_ros import WHEELS

__all__ = ["Window", "WindowError", "StreamTracker", "Verdict", "split_windows"]


class WindowError(ValueError):
    """A malformed window (wrong length, non-finite value, unknown wheel, bad period)."""


@dataclass
class Window:
    """N consecutive samples of one wheel's stream.

    ``arrays`` maps a field name (``wrench``, ``position``, ...) to an (N, 6) array.
    """

    wheel: str
    first_sample: int
    sample_period: float
    final: bool
    t0: float
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    @functools.cached_property
    def n(self) -> int:
        # (cached: read several times per window by the trackers and aligners, issue 12; the
        # arrays of a window are not replaced)
        return next(iter(self.arrays.values())).shape[0] if self.arrays else 0

    @property
    def end(self) -> int:
        """Index one past the last sample."""
        return self.first_sample + self.n

    @classmethod
    def from_flat(cls, *, wheel, first_sample, sample_period, final, t0, where, **flat):
        """Build and validate a window from flat sample-major sequences (6N values each)."""
        if wheel not in WHEELS:
            raise WindowError(f"{where}: unknown wheel {wheel!r} (expected one of {', '.join(WHEELS)})")
        if not (np.isfinite(sample_period) and sample_period > 0):
            raise WindowError(f"{where}: sample_period must be finite and > 0, got {sample_period!r}")
        arrays = {}
        n = None
        for name, values in flat.items():
            a = np.asarray(values, dtype=np.float64)
            if a.ndim != 1 or a.size % 6:
                raise WindowError(f"{where}: field '{name}' has {a.size} values, not a multiple of 6")
            if n is None:
                n = a.size // 6
            elif a.size != 6 * n:
                raise WindowError(
                    f"{where}: field '{name}' has {a.size} values, expected {6 * n} like the others"
                )
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                i = int(bad[0])
                raise WindowError(
                    f"{where}: field '{name}' is not finite at sample {first_sample + i // 6} "
                    f"(channel {i % 6}; {bad.size} bad values in the window)"
                )
            arrays[name] = a.reshape(-1, 6)
        if not n:
            raise WindowError(f"{where}: empty window (no samples)")
        return cls(wheel, int(first_sample), float(sample_period), bool(final), float(t0), arrays)


@dataclass
class Verdict:
    """What a window means for its stream. ``kind``: ok, start, gap, duplicate, overlap."""

    kind: str
    expected: int | None
    got: int
    n: int

    def message(self, stream: str) -> str:
        if self.kind == "gap":
            return (f"{stream}: gap: expected sample {self.expected}, window starts at {self.got} "
                    f"({self.got - self.expected} samples missing: {self.expected}..{self.got - 1})")
        if self.kind == "duplicate":
            return (f"{stream}: duplicate: window {self.got}..{self.got + self.n - 1} was already "
                    f"received (next expected {self.expected}); dropped")
        if self.kind == "overlap":
            return (f"{stream}: overlap: window {self.got}..{self.got + self.n - 1} overlaps samples "
                    f"already received (next expected {self.expected})")
        return f"{stream}: {self.kind} at sample {self.got}"


class StreamTracker:
    """Tracks the next expected ``first_sample`` of one stream.

    The first window starts the stream wherever it starts (``start``). After a ``final`` window
    the stream is closed; the next window starts a new drive.
    """

    def __init__(self) -> None:
        self.expected: int | None = None
        self.closed = False
        self.gaps: list[tuple[int, int]] = []  # (first missing, first present)

    def check(self, first_sample: int, n: int) -> Verdict:
        if self.expected is None or self.closed:
            return Verdict("start", None, first_sample, n)
        if first_sample == self.expected:
            return Verdict("ok", self.expected, first_sample, n)
        if first_sample > self.expected:
            return Verdict("gap", self.expected, first_sample, n)
        if first_sample + n <= self.expected:
            return Verdict("duplicate", self.expected, first_sample, n)
        return Verdict("overlap", self.expected, first_sample, n)

    def advance(self, first_sample: int, n: int, final: bool) -> bool:
        """Accept a window that continues the stream (``check``'s 'ok' verdict, then
        ``accept``) without building the Verdict - the common case (issue 12); False, and
        nothing changed, for any other window (the caller asks ``check``)."""
        if self.closed or self.expected != first_sample:
            return False
        self.expected = first_sample + n
        self.closed = bool(final)
        return True

    def accept(self, verdict: Verdict, final: bool) -> None:
        """Advance after the caller has used the window (never for duplicate/overlap)."""
        if verdict.kind in ("duplicate", "overlap"):
            return
        if verdict.kind == "start":
            self.gaps = []
        if verdict.kind == "gap":
            self.gaps.append((verdict.expected, verdict.got))
        self.expected = verdict.got + verdict.n
        self.closed = bool(final)


def split_windows(n: int, window: int, start: int = 0):
    """Yield (first, stop) index pairs covering ``start..start+n`` in windows of ``window``."""
    if window < 1:
        raise ValueError(f"window must be >= 1 sample, got {window}")
    for first in range(start, start + n, window):
        yield first, min(first + window, start + n)


class Aligner:
    """Joins several contiguous streams sample by sample (e.g. the four wheels' wrench windows,
    or one wheel's wrench and state windows): :meth:`pop` returns the samples that every stream
    has delivered, whatever the window sizes.

    Each stream must be contiguous (check it with a :class:`StreamTracker` first); a stream that
    starts later than the others moves the common start, and the earlier samples of the others
    are dropped (:attr:`dropped` counts them, for the caller to report).
    """

    def __init__(self, names):
        self.names = tuple(names)
        self.on_reset = None     # called after every reset (JoinedInputs: release held windows)
        self.reset()

    def reset(self) -> None:
        self._reset()
        if self.on_reset is not None:
            self.on_reset()

    def _reset(self) -> None:
        self._buf = {n: [] for n in self.names}     # list of (first, {field: (m, 6)}, t0 | None)
        self._end = {n: None for n in self.names}   # one past the last buffered sample
        self._final = {n: False for n in self.names}
        self.start: int | None = None                # drive index of the next sample to pop
        self.dropped = 0
        self.t0: float | None = None                 # time of sample `start`
        self.sample_period: float | None = None

    def add(self, name: str, win: Window) -> None:
        if self.start is None:
            self.start = win.first_sample
            self.sample_period = win.sample_period
            self.t0 = win.t0
        self._buf[name].append((win.first_sample, win.arrays, win.t0))
        self._end[name] = win.end
        self._final[name] = self._final[name] or win.final

    def pieces(self, name: str, after: int) -> list:
        """The buffered pieces ``(first, arrays, t0)`` of stream ``name`` that reach past
        sample ``after`` (t0 None for a piece cut by :meth:`pop`), for :meth:`carry`."""
        return [p for p in self._buf[name] if p[0] + next(iter(p[1].values())).shape[0] > after]

    def drop(self, name: str) -> None:
        """Forget what stream ``name`` has buffered (it starts again with its next window)."""
        self._buf[name] = []
        self._end[name] = None

    def carry(self, name: str, pieces: list) -> None:
        """After a reset: put ``pieces`` (:meth:`pieces`, contiguous) back as the start of
        stream ``name`` (JoinedInputs: what a gap's flush could not join, for the next part of
        the drive; the common start is still set by the next :meth:`add`)."""
        if pieces:
            self._buf[name] = list(pieces)
            self._end[name] = pieces[-1][0] + next(iter(pieces[-1][1].values())).shape[0]

    @property
    def final(self) -> bool:
        """Every stream has delivered its final window and everything common was popped."""
        return all(self._final.values()) and self.available() == 0

    def available(self) -> int:
        ends = list(self._end.values())
        if None in ends or self.start is None:
            return 0
        firsts = [b[0][0] for b in self._buf.values() if b]
        start = max([self.start] + firsts) if len(firsts) == len(self.names) else self.start
        return max(0, min(ends) - start)

    def _pop_whole(self):
        """Issue 12: :meth:`pop` when every stream holds one window that starts at the next
        sample, all of one length (windows cut alike, the common case): those windows' arrays
        as they are (what the general path's slices give), without its searches; else None."""
        start = self.start
        if start is None:
            return None
        n = None
        for b in self._buf.values():
            if len(b) != 1:
                return None
            first, arrays, _t0 = b[0]
            if first != start or not arrays:
                return None
            k = next(iter(arrays.values())).shape[0]
            if n is None:
                n = k
            elif k != n:
                return None
        if not n:
            return None
        out = {}
        for name in self.names:
            out[name] = dict(self._buf[name][0][1])
            self._buf[name] = []
        self.start = start + n
        if self.t0 is not None and self.sample_period:
            self.t0 += n * self.sample_period
        return start, out

    def pop(self):
        """(first, {name: {field: (m, 6)}}) of the common samples, or None when there are none."""
        out = self._pop_whole()
        if out is not None:
            return out
        m = self.available()
        if m == 0:
            return None
        firsts = [b[0][0] for b in self._buf.values()]
        start = max([self.start] + firsts)
        if start > self.start:  # a stream started late: drop what the others had before
            self.dropped += start - self.start
            # the time of the new start: that stream's own stamp (whatever the order in which
            # the streams' windows were added), else counted on from the old start
            t0 = next((b[0][2] for b in self._buf.values() if b[0][0] == start
                       and b[0][2] is not None), None)
            if t0 is not None:
                self.t0 = t0
            elif self.t0 is not None and self.sample_period:
                self.t0 += (start - self.start) * self.sample_period
            self.start = start
        stop = start + m
        out = {}
        for name in self.names:
            pieces: dict[str, list] = {}
            keep = []
            for piece in self._buf[name]:
                first, arrays, _t0 = piece
                end = first + next(iter(arrays.values())).shape[0]
                lo, hi = max(first, start), min(end, stop)
                if hi > lo:
                    whole = lo == first and hi == end     # (no slice: the arrays as they are)
                    for f, a in arrays.items():
                        pieces.setdefault(f, []).append(a if whole else a[lo - first:hi - first])
                if end > stop:
                    keep.append(piece if first >= stop else
                                (stop, {f: a[stop - first:] for f, a in arrays.items()}, None))
            self._buf[name] = keep
            out[name] = {f: np.concatenate(p) if len(p) > 1 else p[0] for f, p in pieces.items()}
        self.start = stop
        if self.t0 is not None and self.sample_period:
            self.t0 += m * self.sample_period
        return start, out
