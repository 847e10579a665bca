"""MTS RPC III time-history files (``.rsp .tim .drv .rpc``): streaming reader and writer.

Written by hand: no maintained library on PyPI reads every variant that real files use, and
none writes them (``rpc-reader`` reads only, little-endian, one frame per group; the tests use
it and ``rpc3-file`` as independent references).

File layout (MTS "RPC III file format"):

* **Header**: ``NUM_HEADER_BLOCKS`` blocks of 512 bytes, each four 128-byte records of a
  keyword (32 bytes) and its value (96 bytes), NUL padded. The first three records are
  ``FORMAT`` (``BINARY`` or ``BINARY_IEEE_LITTLE_END``: little-endian; ``BINARY_IEEE_BIG_END``),
  ``NUM_HEADER_BLOCKS`` and ``NUM_PARAMS`` (records in use); the rest in any order: ``CHANNELS``,
  ``DELTA_T`` [s], ``PTS_PER_FRAME``, ``PTS_PER_GROUP`` (a multiple of it), ``FRAMES``,
  ``HALF_FRAMES`` (0 or 1: a half frame follows the last whole frame), ``DATA_TYPE``
  (``SHORT_INTEGER``: int16 counts, value = count x ``SCALE.CHAN_n``; ``FLOATING_POINT``:
  float32), ``INT_FULL_SCALE`` (largest count used, usually 32752), per channel ``DESC.CHAN_n``,
  ``UNITS.CHAN_n``, ``SCALE.CHAN_n``, ``LOWER_LIMIT.CHAN_n``, ``UPPER_LIMIT.CHAN_n``,
  ``PARTITIONS`` with ``PART.CHAN_n`` (first channel of partition n) / ``PART.NCHAN_n``,
  ``REPEATS`` (rig playback count), optionally ``SAMPLES`` (points per channel).
* **Data**: groups of ``PTS_PER_GROUP`` points: within a group all points of channel 1, then
  of channel 2, ... Every group is stored whole; the last one is padded. Points per channel:
  ``SAMPLES`` when given, else ``FRAMES x PTS_PER_FRAME + HALF_FRAMES x PTS_PER_FRAME / 2``.

Choices where the format leaves room (documented in DESIGN's spirit: what a durability engineer
expects):

* Partitions split the channels into rig control groups; they do not change the data layout.
  They are checked (consecutive, covering every channel once) and kept in the header record.
* ``REPEATS`` is a playback count for a rig: kept, never used to repeat the data.
* Text (descriptions, units) is decoded as UTF-8, else cp1252, else latin-1 (never fails).
  The writer encodes cp1252 where the text allows it (what Windows tools read), else UTF-8.
* The writer pads the last frame with each channel's last value (zeros would add a load cycle
  to a fatigue count) and writes ``SAMPLES``, so that a reader gets the exact length back.
* ``ROADCALC_T0`` (written by :func:`write_rpc3` when the first stamp is not 0): time of the
  first point [s], so that stamps survive a round trip; real files start at 0.

A header that lies is found where it contradicts the file's size or itself (CHANNELS against
the channel keywords, PTS_PER_GROUP against PTS_PER_FRAME and the size, SAMPLES against the
stored points). A lie that keeps both consistent cannot be seen in the file: e.g. PTS_PER_GROUP
doubled with an even number of groups stores the same number of bytes.

Every failure raises :class:`Rpc3Error` (a ``ValueError``) naming the file and the keyword or
the place in the data.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

__all__ = ["Rpc3Channel", "Rpc3Error", "Rpc3Header", "Rpc3Writer", "decode_text", "encode_text",
           "iter_blocks", "read_header", "read_rpc3", "write_rpc3"]

RECORD = 128          # bytes per header record: keyword 32 + value 96
KEY_BYTES = 32
VALUE_BYTES = 96
BLOCK = 512           # bytes per header block (4 records)
#: default largest count of SHORT_INTEGER data (MTS writes 32752 = 2**15 - 16)
INT_FULL_SCALE = 32752
T0_KEY = "ROADCALC_T0"
_FORMATS = {"BINARY": "<", "BINARY_IEEE_LITTLE_END": "<", "BINARY_IEEE_BIG_END": ">"}
_DTYPES = {"SHORT_INTEGER": "i2", "FLOATING_POINT": "f4"}


class Rpc3Error(ValueError):
    """An RPC III file that cannot be read or written as asked (file, keyword, place)."""


def decode_text(raw: bytes) -> str:
    """Header text: UTF-8, else cp1252, else latin-1 (which decodes any byte)."""
    raw = raw.split(b"\0", 1)[0]
    for enc in ("utf-8", "cp1252", "latin-1"):
        try:
            return raw.decode(enc).strip()
        except UnicodeDecodeError:
            continue
    raise AssertionError("latin-1 decodes every byte")  # pragma: no cover


def encode_text(text: str, nbytes: int, where: str) -> bytes:
    """``text`` as cp1252 (UTF-8 when it has characters cp1252 lacks), NUL padded to nbytes."""
    try:
        raw = text.encode("cp1252")
    except UnicodeEncodeError:
        raw = text.encode("utf-8")
    if len(raw) > nbytes or b"\0" in raw:
        raise Rpc3Error(f"{where}: {text!r} does not fit the {nbytes}-byte header field")
    return raw.ljust(nbytes, b"\0")


@dataclass
class Rpc3Channel:
    """One channel of an RPC III file (``index`` counts from 1, as the keywords do)."""
    index: int
    name: str
    unit: str
    scale: float = 1.0
    lower: float | None = None
    upper: float | None = None


@dataclass
class Rpc3Header:
    """The parsed header of an RPC III file and the layout of its data."""
    path: Path
    params: dict[str, str]          # every keyword as read (text), in file order
    byteorder: str                  # '<' or '>'
    data_type: str                  # SHORT_INTEGER or FLOATING_POINT
    delta_t: float                  # [s]
    pts_per_frame: int
    pts_per_group: int
    frames: int
    half_frames: int
    samples: int                    # points per channel
    channels: list[Rpc3Channel]
    data_offset: int                # bytes
    groups: int                     # stored groups
    partitions: list[tuple[int, int]] = field(default_factory=list)   # (first channel, count)
    repeats: int = 1
    t0: float = 0.0                 # time of the first point [s] (ROADCALC_T0, else 0)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.byteorder + _DTYPES[self.data_type])

    @property
    def scales(self) -> np.ndarray:
        """Physical value per stored number, per channel (1 for FLOATING_POINT)."""
        if self.data_type == "FLOATING_POINT":
            return np.ones(len(self.channels))
        return np.array([c.scale for c in self.channels], dtype=np.float64)

    @property
    def duration(self) -> float:
        return self.samples * self.delta_t

    def times(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Times of points start..stop-1 [s]: ``t0 + k DELTA_T``."""
        stop = self.samples if stop is None else stop
        return self.t0 + np.arange(start, stop, dtype=np.float64) * self.delta_t


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
def _int(path, params, key, *, default=None, minimum=None) -> int:
    if key not in params:
        if default is not None:
            return default
        raise Rpc3Error(f"{path}: header keyword {key} missing")
    text = params[key]
    try:
        value = float(text)
    except ValueError:
        raise Rpc3Error(f"{path}: header keyword {key} = {text!r} is not a number") from None
    if not value.is_integer():
        raise Rpc3Error(f"{path}: header keyword {key} = {text!r} is not a whole number")
    value = int(value)
    if minimum is not None and value < minimum:
        raise Rpc3Error(f"{path}: header keyword {key} = {value}, must be >= {minimum}")
    return value


def _float(path, params, key, *, required=True) -> float | None:
    if key not in params:
        if required:
            raise Rpc3Error(f"{path}: header keyword {key} missing")
        return None
    text = params[key]
    try:
        value = float(text)
    except ValueError:
        raise Rpc3Error(f"{path}: header keyword {key} = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise Rpc3Error(f"{path}: header keyword {key} = {text!r} is not finite")
    return value


def read_header(path) -> Rpc3Header:
    """Parse and check the header of an RPC III file against its size.

    Raises
    ------
    Rpc3Error
        Not an RPC III file, an unsupported FORMAT or DATA_TYPE, a keyword missing or not a
        number, PTS_PER_GROUP not a multiple of PTS_PER_FRAME, partitions that do not cover the
        channels, a SAMPLES beyond the stored points, a file shorter (truncated) or longer than
        its header says.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(3 * RECORD)
            if len(head) < 3 * RECORD:
                raise Rpc3Error(f"{path}: {size} bytes, too short for an RPC III header")
            first = [(decode_text(head[i:i + KEY_BYTES]),
                      decode_text(head[i + KEY_BYTES:i + RECORD])) for i in range(0, 3 * RECORD, RECORD)]
            if [k for k, _ in first] != ["FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS"]:
                raise Rpc3Error(f"{path}: not an RPC III file (the header must start with FORMAT, "
                                f"NUM_HEADER_BLOCKS, NUM_PARAMS; found {', '.join(k or '?' for k, _ in first)})")
            p0 = dict(first)
            blocks = _int(path, p0, "NUM_HEADER_BLOCKS", minimum=1)
            nparams = _int(path, p0, "NUM_PARAMS", minimum=3)
            if nparams > 4 * blocks:
                raise Rpc3Error(f"{path}: NUM_PARAMS = {nparams} records do not fit "
                                f"NUM_HEADER_BLOCKS = {blocks} blocks of 4")
            if size < blocks * BLOCK:
                raise Rpc3Error(f"{path}: truncated in the header ({size} bytes, NUM_HEADER_BLOCKS "
                                f"= {blocks} says {blocks * BLOCK})")
            f.seek(0)
            raw = f.read(nparams * RECORD)
    except OSError as err:
        raise Rpc3Error(f"{path}: cannot read: {err.strerror or err}") from None
    params: dict[str, str] = {}
    for i in range(nparams):
        key = decode_text(raw[i * RECORD:i * RECORD + KEY_BYTES])
        if not key:
            continue
        if key in params:
            raise Rpc3Error(f"{path}: header keyword {key} appears twice (record {i + 1})")
        params[key] = decode_text(raw[i * RECORD + KEY_BYTES:(i + 1) * RECORD])

    fmt = params["FORMAT"].upper()
    if fmt not in _FORMATS:
        raise Rpc3Error(f"{path}: FORMAT = {params['FORMAT']!r} not supported "
                        f"(one of {', '.join(_FORMATS)}; ASCII RPC files are not)")
    data_type = params.get("DATA_TYPE", "SHORT_INTEGER").upper()
    if data_type not in _DTYPES:
        raise Rpc3Error(f"{path}: DATA_TYPE = {params['DATA_TYPE']!r} not supported "
                        f"(SHORT_INTEGER or FLOATING_POINT)")
    file_type = params.get("FILE_TYPE", "TIME_HISTORY").upper()
    if file_type != "TIME_HISTORY":
        raise Rpc3Error(f"{path}: FILE_TYPE = {params['FILE_TYPE']!r}: only TIME_HISTORY files hold time series")
    nch = _int(path, params, "CHANNELS", minimum=1)
    delta_t = _float(path, params, "DELTA_T")
    if not delta_t > 0:
        raise Rpc3Error(f"{path}: DELTA_T = {params['DELTA_T']!r} must be > 0 [s]")
    ppf = _int(path, params, "PTS_PER_FRAME", minimum=1)
    ppg = _int(path, params, "PTS_PER_GROUP", minimum=1)
    if ppg % ppf:
        raise Rpc3Error(f"{path}: PTS_PER_GROUP = {ppg} is not a multiple of PTS_PER_FRAME = {ppf}")
    frames = _int(path, params, "FRAMES", minimum=0)
    half = _int(path, params, "HALF_FRAMES", default=0, minimum=0)
    if half > 1:
        raise Rpc3Error(f"{path}: HALF_FRAMES = {half}, must be 0 or 1")
    if half and ppf % 2:
        raise Rpc3Error(f"{path}: HALF_FRAMES = 1 with an odd PTS_PER_FRAME = {ppf}")
    fpg = ppg // ppf
    stored_frames = frames + half
    groups = -(-stored_frames // fpg)
    stored_points = groups * ppg
    samples = frames * ppf + half * (ppf // 2)
    if "SAMPLES" in params:
        samples = _int(path, params, "SAMPLES", minimum=0)
        if samples > stored_points:
            raise Rpc3Error(f"{path}: SAMPLES = {samples} exceeds the {stored_points} points per "
                            f"channel that FRAMES = {frames} and PTS_PER_FRAME = {ppf} store")
    channels = []
    for i in range(1, nch + 1):
        desc = f"DESC.CHAN_{i}"
        if desc not in params and f"SCALE.CHAN_{i}" not in params:
            last = max((int(k.rsplit("_", 1)[1]) for k in params
                        if k.startswith("DESC.CHAN_") and k.rsplit("_", 1)[1].isdigit()), default=0)
            raise Rpc3Error(f"{path}: CHANNELS = {nch} but channel {i} has no DESC.CHAN_{i} / "
                            f"SCALE.CHAN_{i} (the header describes {last} channel(s))")
        scale = 1.0
        if data_type == "SHORT_INTEGER":
            scale = _float(path, params, f"SCALE.CHAN_{i}")
        channels.append(Rpc3Channel(
            index=i, name=params.get(desc, f"CHAN_{i}"), unit=params.get(f"UNITS.CHAN_{i}", ""),
            scale=scale, lower=_float(path, params, f"LOWER_LIMIT.CHAN_{i}", required=False),
            upper=_float(path, params, f"UPPER_LIMIT.CHAN_{i}", required=False)))
    extra = sorted(int(k.rsplit("_", 1)[1]) for k in params
                   if k.startswith("DESC.CHAN_") and k.rsplit("_", 1)[1].isdigit()
                   and int(k.rsplit("_", 1)[1]) > nch)
    if extra:
        raise Rpc3Error(f"{path}: CHANNELS = {nch} but the header describes channel {extra[-1]} "
                        f"(DESC.CHAN_{extra[-1]})")
    partitions = []
    nparts = _int(path, params, "PARTITIONS", default=0, minimum=0)
    expect = 1
    for k in range(1, nparts + 1):
        first_ch = _int(path, params, f"PART.CHAN_{k}", minimum=1)
        count = _int(path, params, f"PART.NCHAN_{k}", minimum=1)
        if first_ch != expect or first_ch + count - 1 > nch:
            raise Rpc3Error(f"{path}: partition {k} (PART.CHAN_{k} = {first_ch}, PART.NCHAN_{k} = "
                            f"{count}) does not continue at channel {expect} within CHANNELS = {nch}")
        partitions.append((first_ch, count))
        expect = first_ch + count
    if nparts and expect != nch + 1:
        raise Rpc3Error(f"{path}: the {nparts} partition(s) cover channels 1..{expect - 1}, "
                        f"CHANNELS = {nch}")
    repeats = _int(path, params, "REPEATS", default=1, minimum=0)
    t0 = _float(path, params, T0_KEY, required=False) or 0.0
    header = Rpc3Header(path=path, params=params, byteorder=_FORMATS[fmt], data_type=data_type,
                        delta_t=delta_t, pts_per_frame=ppf, pts_per_group=ppg, frames=frames,
                        half_frames=half, samples=samples, channels=channels,
                        data_offset=blocks * BLOCK, groups=groups, partitions=partitions,
                        repeats=repeats, t0=t0)
    expected = header.data_offset + groups * ppg * nch * header.dtype.itemsize
    if size != expected:
        what = "truncated" if size < expected else "longer than its header says"
        group_bytes = ppg * nch * header.dtype.itemsize
        held = (size - header.data_offset) // group_bytes
        raise Rpc3Error(
            f"{path}: {what}: CHANNELS = {nch}, PTS_PER_GROUP = {ppg}, FRAMES = {frames}"
            f"{', HALF_FRAMES = 1' if half else ''} ({data_type}) need {expected} bytes, the file "
            f"has {size}" + (f" (data end in group {held + 1} of {groups}, before sample "
                             f"{held * ppg} of {samples})" if size < expected else ""))
    return header


def iter_blocks(header: Rpc3Header, *, groups_per_block: int | None = None,
                target_points: int = 65536) -> Iterator[tuple[int, np.ndarray]]:
    """Stream the data: ``(first point index, values (m, channels) float64)`` per block.

    Values are physical (counts x SCALE for SHORT_INTEGER). A block holds whole groups
    (about ``target_points`` points per channel), the last one cut at ``header.samples``.
    """
    nch = len(header.channels)
    ppg = header.pts_per_group
    if groups_per_block is None:
        groups_per_block = max(1, target_points // ppg)
    dtype = header.dtype
    scales = header.scales
    group_values = ppg * nch
    start = 0
    with open(header.path, "rb") as f:
        f.seek(header.data_offset)
        g = 0
        while g < header.groups and start < header.samples:
            ng = min(groups_per_block, header.groups - g)
            raw = np.fromfile(f, dtype=dtype, count=ng * group_values)
            if raw.size != ng * group_values:
                raise Rpc3Error(f"{header.path}: data end early in group {g + 1 + raw.size // group_values}"
                                f" (the file changed while read)")
            # (groups, channels, points) -> (groups * points, channels)
            block = raw.reshape(ng, nch, ppg).transpose(0, 2, 1).reshape(ng * ppg, nch)
            m = min(ng * ppg, header.samples - start)
            out = block[:m].astype(np.float64)
            if header.data_type == "SHORT_INTEGER":
                out *= scales
            yield start, out
            start += m
            g += ng


def read_rpc3(path) -> tuple[Rpc3Header, np.ndarray]:
    """Whole file: ``(header, values (samples, channels) float64)``."""
    header = read_header(path)
    data = np.empty((header.samples, len(header.channels)), dtype=np.float64)
    for start, block in iter_blocks(header):
        data[start:start + block.shape[0]] = block
    return header, data


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
def _fmt(value: float) -> str:
    return repr(float(value))


class Rpc3Writer:
    """Streaming RPC III writer: ``write(block)`` any number of times, then ``close()``.

    Parameters
    ----------
    path : path
        File to create (replaced if it exists).
    names, units : sequence of str
        Per channel description (``DESC.CHAN_n``) and unit (``UNITS.CHAN_n``).
    delta_t : float
        Sample period [s].
    scales : sequence of float or None
        SHORT_INTEGER: physical value per count per channel (values must stay within
        ``int_full_scale`` counts); None writes FLOATING_POINT (float32).
    pts_per_frame, frames_per_group : int
        Data layout (default 1024 points per frame, one frame per group).
    byteorder : '<' or '>'
        ``BINARY_IEEE_LITTLE_END`` or ``BINARY_IEEE_BIG_END``.
    half_frames : bool
        Let the last points form a half frame (``HALF_FRAMES = 1``) when they fit one.
    partitions : sequence of int, optional
        Channels per partition (default one partition of all channels).
    params : dict, optional
        Further keywords (e.g. ``REPEATS``, ``TIME_TYPE``, ``ROADCALC_T0``), written as text.
    limits : sequence of (lower, upper), optional
        ``LOWER_LIMIT`` / ``UPPER_LIMIT`` per channel (default: filled at close from the data).
    write_samples : bool
        Write the ``SAMPLES`` keyword (default True).
    """

    def __init__(self, path, names: Sequence[str], units: Sequence[str], delta_t: float, *,
                 scales: Sequence[float] | None = None, pts_per_frame: int = 1024,
                 frames_per_group: int = 1, byteorder: str = "<", half_frames: bool = False,
                 partitions: Sequence[int] | None = None, params: dict | None = None,
                 int_full_scale: int = INT_FULL_SCALE, write_samples: bool = True):
        self.path = Path(path)
        self.names, self.units = [str(n) for n in names], [str(u) for u in units]
        nch = len(self.names)
        if nch == 0 or len(self.units) != nch:
            raise Rpc3Error(f"{self.path}: {nch} channel names and {len(self.units)} units")
        if not (math.isfinite(delta_t) and delta_t > 0):
            raise Rpc3Error(f"{self.path}: DELTA_T = {delta_t} must be a finite period > 0 [s]")
        if byteorder not in ("<", ">"):
            raise Rpc3Error(f"{self.path}: byteorder {byteorder!r} is not '<' or '>'")
        if pts_per_frame < 2 or (half_frames and pts_per_frame % 2) or frames_per_group < 1:
            raise Rpc3Error(f"{self.path}: bad layout PTS_PER_FRAME = {pts_per_frame}, "
                            f"{frames_per_group} frames per group")
        self.delta_t = float(delta_t)
        self.float = scales is None
        self.scales = np.ones(nch) if self.float else np.asarray(scales, dtype=np.float64)
        if self.scales.shape != (nch,) or not (np.isfinite(self.scales) & (self.scales > 0)).all():
            raise Rpc3Error(f"{self.path}: scales must be {nch} finite numbers > 0")
        self.int_full_scale = int(int_full_scale)
        self.ppf, self.fpg = int(pts_per_frame), int(frames_per_group)
        self.ppg = self.ppf * self.fpg
        self.byteorder = byteorder
        self.half_frames = bool(half_frames)
        self.partitions = list(partitions) if partitions else [nch]
        if sum(self.partitions) != nch or min(self.partitions) < 1:
            raise Rpc3Error(f"{self.path}: partitions {self.partitions} do not add up to {nch} channels")
        self.extra = {str(k): str(v) for k, v in (params or {}).items()}
        self.write_samples = write_samples
        self.dtype = np.dtype(byteorder + ("f4" if self.float else "i2"))
        self.samples = 0
        self._pending = np.empty((0, nch), dtype=np.float64)
        self._last = None
        self._lo = np.full(nch, np.inf)
        self._hi = np.full(nch, -np.inf)
        self._keys = self._header_keys()
        self._f = open(self.path, "wb")
        self._closed = False
        self._f.write(self._header_bytes(frames=0, half=0, samples=0))

    # header: fixed records, values of FRAMES/SAMPLES/limits patched at close
    def _header_keys(self) -> list[str]:
        keys = ["FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS", "FILE_TYPE", "TIME_TYPE", "DATA_TYPE",
                "CHANNELS", "DELTA_T", "PTS_PER_FRAME", "PTS_PER_GROUP", "FRAMES", "HALF_FRAMES"]
        if self.write_samples:
            keys.append("SAMPLES")
        keys += ["REPEATS", "BYPASS_FILTER"]
        if not self.float:
            keys.append("INT_FULL_SCALE")
        keys.append("PARTITIONS")
        for k in range(1, len(self.partitions) + 1):
            keys += [f"PART.CHAN_{k}", f"PART.NCHAN_{k}"]
        for i in range(1, len(self.names) + 1):
            keys += [f"DESC.CHAN_{i}", f"UNITS.CHAN_{i}", f"SCALE.CHAN_{i}",
                     f"LOWER_LIMIT.CHAN_{i}", f"UPPER_LIMIT.CHAN_{i}", f"MAP.CHAN_{i}"]
        keys += [k for k in self.extra if k not in keys]
        return keys

    def _values(self, frames: int, half: int, samples: int) -> dict[str, str]:
        nblocks = -(-len(self._keys) // 4)
        v = {"FORMAT": "BINARY_IEEE_BIG_END" if self.byteorder == ">" else "BINARY_IEEE_LITTLE_END",
             "NUM_HEADER_BLOCKS": str(nblocks), "NUM_PARAMS": str(len(self._keys)),
             "FILE_TYPE": "TIME_HISTORY", "TIME_TYPE": "RESPONSE",
             "DATA_TYPE": "FLOATING_POINT" if self.float else "SHORT_INTEGER",
             "CHANNELS": str(len(self.names)), "DELTA_T": _fmt(self.delta_t),
             "PTS_PER_FRAME": str(self.ppf), "PTS_PER_GROUP": str(self.ppg), "FRAMES": str(frames),
             "HALF_FRAMES": str(half), "SAMPLES": str(samples), "REPEATS": "1",
             "BYPASS_FILTER": "0", "INT_FULL_SCALE": str(self.int_full_scale),
             "PARTITIONS": str(len(self.partitions))}
        first = 1
        for k, count in enumerate(self.partitions, 1):
            v[f"PART.CHAN_{k}"], v[f"PART.NCHAN_{k}"] = str(first), str(count)
            first += count
        for i, (name, unit) in enumerate(zip(self.names, self.units), 1):
            lo = self._lo[i - 1] if np.isfinite(self._lo[i - 1]) else 0.0
            hi = self._hi[i - 1] if np.isfinite(self._hi[i - 1]) else 0.0
            v.update({f"DESC.CHAN_{i}": name, f"UNITS.CHAN_{i}": unit,
                      f"SCALE.CHAN_{i}": _fmt(self.scales[i - 1]),
                      f"LOWER_LIMIT.CHAN_{i}": _fmt(lo), f"UPPER_LIMIT.CHAN_{i}": _fmt(hi),
                      f"MAP.CHAN_{i}": str(i)})
        v.update(self.extra)
        return v

    def _header_bytes(self, frames: int, half: int, samples: int) -> bytes:
        values = self._values(frames, half, samples)
        out = bytearray()
        for key in self._keys:
            out += encode_text(key, KEY_BYTES, f"{self.path}: keyword")
            out += encode_text(values[key], VALUE_BYTES, f"{self.path}: {key}")
        nblocks = int(values["NUM_HEADER_BLOCKS"])
        return bytes(out.ljust(nblocks * BLOCK, b"\0"))

    def _encode(self, values: np.ndarray) -> np.ndarray:
        """(m, channels) physical -> stored numbers (range checked in :meth:`write`)."""
        if self.float:
            return values.astype(self.dtype)
        return np.rint(values / self.scales).astype(self.dtype)

    def _write_groups(self, values: np.ndarray) -> None:
        ng = values.shape[0] // self.ppg
        nch = values.shape[1]
        stored = self._encode(values)
        # (groups * points, channels) -> (groups, channels, points): channel-major per group
        self._f.write(stored.reshape(ng, self.ppg, nch).transpose(0, 2, 1).tobytes())

    def write(self, block) -> None:
        """Append samples: ``block`` (m, channels) physical values."""
        if self._closed:
            raise Rpc3Error(f"{self.path}: writer is closed")
        block = np.asarray(block, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != len(self.names):
            raise Rpc3Error(f"{self.path}: block must have shape (m, {len(self.names)}), got {block.shape}")
        bad = ~np.isfinite(block)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise Rpc3Error(f"{self.path}: channel {self.names[j]}: non-finite value at sample "
                            f"{self.samples + int(i)}")
        if block.shape[0] == 0:
            return
        if not self.float:
            over = np.abs(np.rint(block / self.scales)) > self.int_full_scale
            if over.any():
                i, j = np.argwhere(over)[0]
                raise Rpc3Error(f"{self.path}: channel {self.names[j]}: value {float(block[i, j])!r} at "
                                f"sample {self.samples + int(i)} exceeds {self.int_full_scale} counts "
                                f"of SCALE {float(self.scales[j])!r}")
        self._lo = np.minimum(self._lo, block.min(axis=0))
        self._hi = np.maximum(self._hi, block.max(axis=0))
        data = np.concatenate([self._pending, block]) if self._pending.size else block
        whole = (data.shape[0] // self.ppg) * self.ppg
        if whole:
            self._write_groups(data[:whole])
        self._pending = data[whole:].copy()
        self._last = block[-1].copy()
        self.samples += block.shape[0]

    def close(self) -> None:
        """Pad the last frame (each channel's last value), write the tail, patch the header."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.samples == 0:
                raise Rpc3Error(f"{self.path}: no samples written")
            rest = self._pending.shape[0]
            frames, half = self.samples // self.ppf, 0
            tail = self.samples - frames * self.ppf
            if tail:
                if self.half_frames and tail <= self.ppf // 2:
                    half = 1
                else:
                    frames += 1
            if rest:
                pad = np.repeat(self._last[None, :], self.ppg - rest, axis=0)
                self._write_groups(np.concatenate([self._pending, pad]))
            self._f.seek(0)
            self._f.write(self._header_bytes(frames=frames, half=half, samples=self.samples))
            self._f.close()
        except BaseException:
            self._f.close()
            try:
                os.unlink(self.path)
            except OSError:
                pass
            raise

    def abort(self) -> None:
        """Close and delete the file (nothing half-written stays)."""
        if not self._closed:
            self._closed = True
            self._f.close()
        try:
            os.unlink(self.path)
        except OSError:
            pass

    def __enter__(self) -> "Rpc3Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def scales_for(data: np.ndarray, int_full_scale: int = INT_FULL_SCALE) -> np.ndarray:
    """SHORT_INTEGER scale per channel from its range: ``max |x| / INT_FULL_SCALE`` (1 for an
    all-zero channel), so that the quantisation error is at most SCALE / 2."""
    peak = np.abs(np.asarray(data, dtype=np.float64)).max(axis=0)
    scale = peak / int_full_scale
    return np.where(scale > 0, scale, 1.0)


def write_rpc3(path, names, units, data, delta_t, *, float32: bool = False, t0: float = 0.0,
               params: dict | None = None, **layout) -> None:
    """Write a whole (samples, channels) array; 16-bit scaled to each channel's range unless
    ``float32``. ``t0`` != 0 is stored as ``ROADCALC_T0``. ``layout`` goes to :class:`Rpc3Writer`."""
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[0] == 0:
        raise Rpc3Error(f"{path}: data must have shape (samples >= 1, channels), got {data.shape}")
    extra = dict(params or {})
    if t0:
        extra[T0_KEY] = _fmt(t0)
    finite = np.isfinite(data)
    scales = None
    if not float32:
        scales = scales_for(np.where(finite, data, 0.0), layout.get("int_full_scale", INT_FULL_SCALE))
    with Rpc3Writer(path, names, units, delta_t, scales=scales, params=extra, **layout) as w:
        for start in range(0, data.shape[0], 65536):
            w.write(data[start:start + 65536])
