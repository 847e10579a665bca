"""Data exchange with durability tools: RPC III, ASAM MDF4 and CSV into bags and back
(DESIGN.md, "Command line": ``roadcalc import`` and ``roadcalc export``; issue 10).

Import (:func:`import_file`)
    A file and a map (YAML, DESIGN.md) become a drive bag of the contract:
    ``/spindle/<w>/wrench`` (WrenchStamped, frame ``<w>_spindle``), ``/spindle/joint_states``
    (JointState, names ``fl fr rl rr``, position = unwrapped spin angle [rad], velocity = the
    map's ``omega`` channel or else the central difference of the angle [rad/s]) and
    ``/chassis/imu`` (Imu, frame ``imu_link``, ``angular_velocity`` [rad/s],
    ``linear_acceleration`` = specific force [m/s^2], no orientation:
    ``orientation_covariance[0] = -1``, REP 145). Units come from the file (or the map's
    ``units:``) and are converted by :mod:`roadcalc_ros.io.units`; ``factor:`` then maps
    transducer axes to road axes. A number instead of a channel name is a constant in SI and
    road axes (no factor applied).

    Stamps come from the file's time base: RPC III ``DELTA_T`` (from 0, or ``ROADCALC_T0``),
    the MDF4 channel group's master channel, a CSV time column (map ``time:``, default a column
    named ``time`` or ``t``) or the map's ``rate:`` [Hz]. Stamps read from a file whose jitter
    is below 1 % of the period are snapped to the uniform grid (the largest shift is reported);
    more jitter is refused. The wrench channels (all wheels), the angle channels and the IMU
    channels must each be on one time base (the three may differ, DESIGN allows each sensor
    its own rate); otherwise the import is refused unless ``resample`` [Hz] is given, which
    puts every mapped channel on one grid of that rate: ``scipy.signal.resample_poly``
    (polyphase FIR, Kaiser window) by the rational ratio of the rates, then linear
    interpolation onto the common grid (latest start to earliest end); the summary and the
    bag's metadata say so.

    RPC III is streamed group by group (memory independent of the drive's length); MDF4 and
    CSV channels are read whole (8 bytes per sample of each mapped channel) and written in the
    same blocks. Messages are written in batches (:mod:`roadcalc_ros.io.msgbatch`).

    The bag's ``metadata.yaml`` ``custom_data`` keeps ``roadcalc_ros.import`` (JSON: source,
    format, map, channel -> unit and factor, time bases, jitter, resampling) and the file's own
    header: ``rpc3.<KEYWORD>`` for every RPC III keyword, ``mdf4.comment`` and
    ``mdf4.group<i>.comment`` for MDF4.

Export (:func:`export_bag`)
    By the extension (``.rsp .tim .drv .rpc``, ``.mf4``, ``.csv``): the bag's wrench and
    profile topics by default, channels ``<w>_Fx..<w>_Mz`` [N, N*m] and ``<w>_ux..<w>_urz``
    [m, rad]; with ``topics`` also states (``<w>_x..<w>_rz``, ``<w>_vx..``, ``<w>_ax..``), joint
    states (``<w>_angle``, ``<w>_omega``) and IMU (``imu_ax..imu_az``, ``imu_wx..imu_wz``), the
    names the import map uses. RPC III 16-bit scales each channel to its range (error <= SCALE/2
    = max|x| / 65504), ``float32`` writes FLOATING_POINT; one time base per file
    (``ROADCALC_T0`` keeps the first stamp). MDF4 (asammdf): float64, one channel group per time
    base, names, units, comments. CSV: ``time [s]`` then ``name [unit]`` columns, 17 significant
    digits (exact float64), one time base.

Output is written beside its destination under a hidden temporary name and renamed when
complete: an error or an interruption leaves nothing at ``-o``.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from roadcalc_ros import WHEELS
from roadcalc_ros.core.models.sensors import ImuRecord, JointRecord
from roadcalc_ros.io.units import SI_UNIT, UnitError, si_factor

__all__ = ["ExchangeError", "ImportMap", "export_bag", "import_file", "load_map",
           "write_imu", "write_joint_states", "RPC_SUFFIXES", "JOINT_TOPIC", "IMU_TOPIC"]

RPC_SUFFIXES = (".rsp", ".tim", ".drv", ".rpc")
MDF_SUFFIXES = (".mf4", ".mdf")
CSV_SUFFIXES = (".csv",)
JOINT_TOPIC = "/spindle/joint_states"
IMU_TOPIC = "/chassis/imu"
JOINT_TYPE = "sensor_msgs/msg/JointState"
IMU_TYPE = "sensor_msgs/msg/Imu"
IMPORT_KEY = "roadcalc_ros.import"
#: jitter of a file's time stamps snapped to the uniform grid, as a fraction of the period
JITTER_SNAP = 0.01
BLOCK = 65536   # samples per written block

LOADS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
WHEEL_KEYS = LOADS + ("angle", "omega")
IMU_KEYS = ("ax", "ay", "az", "wx", "wy", "wz")
DIMENSION = {"Fx": "force", "Fy": "force", "Fz": "force", "Mx": "moment", "My": "moment",
             "Mz": "moment", "angle": "angle", "omega": "angular_velocity",
             "ax": "acceleration", "ay": "acceleration", "az": "acceleration",
             "wx": "angular_velocity", "wy": "angular_velocity", "wz": "angular_velocity"}


class ExchangeError(ValueError):
    """Bad input to import or export: one line naming the file and the channel, key or sample."""


# --------------------------------------------------------------------------------------------
# the map
# --------------------------------------------------------------------------------------------
@dataclass
class ImportMap:
    """The parsed map: ``wheels[w][key]`` and ``imu[key]`` are a channel name or a constant."""
    path: Path
    wheels: dict[str, dict[str, str | float]]
    imu: dict[str, str | float]
    factor: dict[str, float]
    units: dict[str, str]
    time: str | None = None
    rate: float | None = None
    raw: dict = field(default_factory=dict)


def load_map(path) -> ImportMap:
    """Read and check a map YAML (DESIGN.md, ``roadcalc import``); ExchangeError names the key."""
    import yaml
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExchangeError(f"{path}: map file not found") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ExchangeError(f"{path}: cannot read the map: {' '.join(str(err).split())}") from None
    if not isinstance(data, dict):
        raise ExchangeError(f"{path}: the map must be a YAML mapping with 'wheels:'")
    allowed = ("wheels", "imu", "factor", "units", "time", "rate")
    for key in data:
        if key not in allowed:
            raise ExchangeError(f"{path}: unknown key {key!r} (allowed: {', '.join(allowed)})")

    def ref(where, value):
        if isinstance(value, bool) or value is None or not isinstance(value, (str, int, float)):
            raise ExchangeError(f"{path}: {where}: {value!r} is neither a channel name nor a number")
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                raise ExchangeError(f"{path}: {where}: constant {value!r} is not finite")
            return float(value)
        if not value.strip():
            raise ExchangeError(f"{path}: {where}: empty channel name")
        return value

    wheels_in = data.get("wheels")
    if not isinstance(wheels_in, dict) or not wheels_in:
        raise ExchangeError(f"{path}: 'wheels' must map wheels ({', '.join(WHEELS)}) to their channels")
    wheels: dict[str, dict[str, str | float]] = {}
    for w, comps in wheels_in.items():
        if w not in WHEELS:
            raise ExchangeError(f"{path}: wheels.{w}: unknown wheel (one of {', '.join(WHEELS)})")
        if not isinstance(comps, dict):
            raise ExchangeError(f"{path}: wheels.{w}: must map components ({', '.join(WHEEL_KEYS)}) to channels")
        for c in comps:
            if c not in WHEEL_KEYS:
                raise ExchangeError(f"{path}: wheels.{w}.{c}: unknown component (one of {', '.join(WHEEL_KEYS)})")
        missing = [c for c in LOADS if c not in comps]
        if missing:
            raise ExchangeError(f"{path}: wheels.{w}: load component(s) {', '.join(missing)} missing "
                                f"(all six per wheel: a number for a constant)")
        if "omega" in comps and "angle" not in comps:
            raise ExchangeError(f"{path}: wheels.{w}.omega given without wheels.{w}.angle")
        wheels[w] = {c: ref(f"wheels.{w}.{c}", v) for c, v in comps.items()}
    with_angle = [w for w in wheels if "angle" in wheels[w]]
    if with_angle and sorted(with_angle, key=WHEELS.index) != list(WHEELS):
        lacking = [w for w in WHEELS if w not in with_angle]
        raise ExchangeError(f"{path}: wheels.{lacking[0]}.angle missing: /spindle/joint_states needs "
                            f"the angle of all four wheels (given for {', '.join(with_angle)})")
    imu_in = data.get("imu") or {}
    if not isinstance(imu_in, dict):
        raise ExchangeError(f"{path}: 'imu' must map {', '.join(IMU_KEYS)} to channels")
    for c in imu_in:
        if c not in IMU_KEYS:
            raise ExchangeError(f"{path}: imu.{c}: unknown component (one of {', '.join(IMU_KEYS)})")
    if imu_in:
        missing = [c for c in IMU_KEYS if c not in imu_in]
        if missing:
            raise ExchangeError(f"{path}: imu: component(s) {', '.join(missing)} missing "
                                f"(all six: a number for a constant)")
    imu = {c: ref(f"imu.{c}", v) for c, v in imu_in.items()}
    factor_in = data.get("factor") or {}
    if not isinstance(factor_in, dict):
        raise ExchangeError(f"{path}: 'factor' must map '<wheel>.<component>' or 'imu.<component>' to numbers")
    factor: dict[str, float] = {}
    for key, value in factor_in.items():
        parts = str(key).split(".")
        ok = len(parts) == 2 and ((parts[0] in wheels and parts[1] in wheels[parts[0]])
                                  or (parts[0] == "imu" and parts[1] in imu))
        if not ok:
            raise ExchangeError(f"{path}: factor.{key}: not a mapped component ('<wheel>.<component>' "
                                f"or 'imu.<component>' of this map)")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ExchangeError(f"{path}: factor.{key}: {value!r} is not a finite number")
        factor[str(key)] = float(value)
    units_in = data.get("units") or {}
    if not isinstance(units_in, dict) or not all(isinstance(v, str) for v in units_in.values()):
        raise ExchangeError(f"{path}: 'units' must map channel names to unit strings")
    tcol = data.get("time")
    if tcol is not None and not isinstance(tcol, str):
        raise ExchangeError(f"{path}: time: {tcol!r} must be the name of the time column")
    rate = data.get("rate")
    if rate is not None:
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate > 0):
            raise ExchangeError(f"{path}: rate: {rate!r} must be a sample rate > 0 [Hz]")
        rate = float(rate)
    return ImportMap(path=path, wheels=wheels, imu=imu, factor=factor,
                     units={str(k): v for k, v in units_in.items()}, time=tcol, rate=rate, raw=data)


# --------------------------------------------------------------------------------------------
# sources
# --------------------------------------------------------------------------------------------
@dataclass
class TimeBase:
    """A uniform time base of a file: t_k = t0 + k period, k < n."""
    key: str
    t0: float
    period: float
    n: int
    origin: str
    jitter: float = 0.0        # largest shift snapped away [s]

    def times(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        stop = self.n if stop is None else stop
        return self.t0 + np.arange(start, stop, dtype=np.float64) * self.period

    def same_as(self, other: "TimeBase") -> bool:
        return (self.n == other.n and abs(self.period - other.period) <= 1e-9 * self.period
                and abs(self.t0 - other.t0) <= JITTER_SNAP * self.period)

    def describe(self) -> dict:
        return {"t0": self.t0, "rate_hz": 1.0 / self.period, "period_s": self.period,
                "samples": self.n, "origin": self.origin, "jitter_snapped_s": self.jitter}


def uniform_base(path, key: str, origin: str, t: np.ndarray) -> TimeBase:
    """A :class:`TimeBase` from stamps; jitter < 1 % of the period is snapped to the grid."""
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    if n == 0:
        raise ExchangeError(f"{path}: {origin}: no samples")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ExchangeError(f"{path}: {origin}: time at sample {int(bad[0])} is not finite")
    if n == 1:
        raise ExchangeError(f"{path}: {origin}: one sample, no sample period")
    step = np.diff(t)
    back = np.flatnonzero(step <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise ExchangeError(f"{path}: {origin}: time not increasing at sample {k} "
                            f"({t[k - 1]!r} -> {t[k]!r} s)")
    period = (t[-1] - t[0]) / (n - 1)
    dev = t - (t[0] + np.arange(n) * period)
    k = int(np.argmax(np.abs(dev)))
    if abs(dev[k]) > JITTER_SNAP * period:
        raise ExchangeError(f"{path}: {origin}: not uniformly sampled: sample {k} at {t[k]!r} s is "
                            f"{dev[k]:+.3g} s off the grid of period {period:.6g} s (more than "
                            f"{JITTER_SNAP:.0%} of it); resample the file in its tool first")
    return TimeBase(key=key, t0=float(t[0]), period=float(period), n=n, origin=origin,
                    jitter=float(abs(dev[k])))


@dataclass
class SourceChannel:
    name: str
    unit: str
    base: str
    comment: str = ""
    locator: Any = None       # format-specific (column index, (group, index), ...)


class Source:
    """A file's channels and time bases (subclasses: RPC III, MDF4, CSV)."""
    format = "?"

    def __init__(self, path: Path):
        self.path = path
        self.channels: dict[str, SourceChannel] = {}
        self.duplicates: dict[str, list[str]] = {}
        self.bases: dict[str, TimeBase] = {}
        self.meta: dict[str, str] = {}

    def _add(self, ch: SourceChannel, where: str) -> None:
        if ch.name in self.channels:
            self.duplicates.setdefault(ch.name, [self._where(self.channels[ch.name])]).append(where)
            return
        self.channels[ch.name] = ch

    def _where(self, ch: SourceChannel) -> str:
        return str(ch.locator)

    def channel(self, name: str, key: str) -> SourceChannel:
        if name in self.duplicates:
            raise ExchangeError(f"{self.path}: {key}: channel name {name!r} is not unique in the file "
                                f"({', '.join(self.duplicates[name])}): ambiguous")
        if name not in self.channels:
            names = list(self.channels)
            shown = ", ".join(names[:60]) + (f", ... ({len(names)} in all)" if len(names) > 60 else "")
            raise ExchangeError(f"{self.path}: {key}: no channel {name!r} in the file (channels: {shown})")
        return self.channels[name]

    def blocks(self, names: list[str], block: int | None = None
               ) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """Stream ``names`` (all on one time base): ``(first sample, {name: values})``."""
        block = block or BLOCK
        data = self.read(names)
        n = next(iter(data.values())).shape[0] if data else 0
        for start in range(0, n, block):
            yield start, {k: v[start:start + block] for k, v in data.items()}

    def read(self, names: list[str]) -> dict[str, np.ndarray]:
        raise NotImplementedError


class Rpc3Source(Source):
    format = "RPC III"

    def __init__(self, path: Path):
        super().__init__(path)
        from roadcalc_ros.io.rpc3 import Rpc3Error, read_header
        try:
            self.header = read_header(path)
        except Rpc3Error as err:
            raise ExchangeError(str(err)) from None
        h = self.header
        for c in h.channels:
            self._add(SourceChannel(c.name, c.unit, "rpc", locator=c.index - 1), f"channel {c.index}")
        self.bases["rpc"] = TimeBase("rpc", h.t0, h.delta_t, h.samples, "DELTA_T")
        self.meta = {f"rpc3.{k}": v for k, v in h.params.items()}

    def _where(self, ch):
        return f"channel {ch.locator + 1}"

    def blocks(self, names, block=None):
        from roadcalc_ros.io.rpc3 import Rpc3Error, iter_blocks
        block = block or BLOCK
        cols = [self.channels[n].locator for n in names]
        try:
            for start, values in iter_blocks(self.header, target_points=block):
                yield start, {n: values[:, c] for n, c in zip(names, cols)}
        except Rpc3Error as err:
            raise ExchangeError(str(err)) from None

    def read(self, names):
        out = {n: np.empty(self.header.samples) for n in names}
        for start, vals in self.blocks(names):
            for n, v in vals.items():
                out[n][start:start + v.shape[0]] = v
        return out


class Mdf4Source(Source):
    format = "MDF4"

    def __init__(self, path: Path):
        super().__init__(path)
        try:
            from asammdf import MDF
            self.mdf = MDF(str(path))
        except Exception as err:   # asammdf raises many kinds on a bad file
            raise ExchangeError(f"{path}: not a readable MDF file: {' '.join(str(err).split())}") from None
        comment = _mdf_text(self.mdf.header.comment)
        if comment:
            self.meta["mdf4.comment"] = comment
        self._masters: dict[int, int | None] = {}
        for gi, group in enumerate(self.mdf.groups):
            n = int(group.channel_group.cycles_nr)
            master = self.mdf.masters_db.get(gi)
            self._masters[gi] = master
            gc = _mdf_text(group.channel_group.comment)
            if gc:
                self.meta[f"mdf4.group{gi}.comment"] = gc
            if n == 0:
                continue
            for ci, ch in enumerate(group.channels):
                if ci == master:
                    continue
                self._add(SourceChannel(ch.name, ch.unit or "", f"group{gi}", _mdf_text(ch.comment),
                                        locator=(gi, ci)), f"group {gi} channel {ci}")

    def _where(self, ch):
        return f"group {ch.locator[0]} channel {ch.locator[1]}"

    # direct reading of sorted, uncompressed data blocks (DT) of plain numeric channels: the
    # records are read once, block by block, with numpy (asammdf's get reads a group's records
    # again for every channel; select holds all of them and their copies at once)
    _DTYPES = {(0, 8): "u1", (0, 16): "<u2", (0, 32): "<u4", (0, 64): "<u8",
               (1, 16): ">u2", (1, 32): ">u4", (1, 64): ">u8",
               (2, 8): "i1", (2, 16): "<i2", (2, 32): "<i4", (2, 64): "<i8",
               (3, 16): ">i2", (3, 32): ">i4", (3, 64): ">i8",
               (4, 32): "<f4", (4, 64): "<f8", (5, 32): ">f4", (5, 64): ">f8"}

    def _direct(self, gi: int, cis: list[int]):
        """[(byte offset, dtype)] of the channels, or None when asammdf must read them."""
        g = self.mdf.groups[gi]
        cg = g.channel_group
        if not getattr(g, "sorted", False) or getattr(g.data_group, "record_id_len", 1):
            return None
        blocks = list(getattr(g, "data_blocks", []) or [])
        stored = sum(int(b.original_size) for b in blocks)
        rs = int(cg.samples_byte_nr) + int(cg.invalidation_bytes_nr)
        if not blocks or rs <= 0 or stored != rs * int(cg.cycles_nr):
            return None
        if any(b.block_type != 0 or b.original_size != b.compressed_size for b in blocks):
            return None
        out = []
        for ci in cis:
            ch = g.channels[ci]
            dt = self._DTYPES.get((int(ch.data_type), int(ch.bit_count)))
            if (dt is None or ch.conversion is not None or ch.bit_offset or ch.flags & 0x2
                    or ch.channel_type not in (0, 2)
                    or ch.byte_offset + int(ch.bit_count) // 8 > cg.samples_byte_nr):
                return None
            out.append((int(ch.byte_offset), np.dtype(dt)))
        return out

    def _iter_direct(self, gi: int, layout, target: int):
        """Yield (m, k) float64 arrays of the channels in ``layout``, about ``target`` records each."""
        g = self.mdf.groups[gi]
        rs = int(g.channel_group.samples_byte_nr) + int(g.channel_group.invalidation_bytes_nr)
        left = b""
        pending: list[bytes] = []
        have = 0

        def emit(buf: bytes):
            rec = np.frombuffer(buf, dtype=np.uint8).reshape(-1, rs)
            out = np.empty((rec.shape[0], len(layout)))
            for j, (off, dt) in enumerate(layout):
                out[:, j] = np.ascontiguousarray(rec[:, off:off + dt.itemsize]).view(dt).ravel()
            return out

        with open(self.path, "rb") as f:
            for b in g.data_blocks:
                f.seek(int(b.address))
                data = f.read(int(b.original_size))
                if len(data) != int(b.original_size):
                    raise ExchangeError(f"{self.path}: channel group {gi}: data block at byte "
                                        f"{int(b.address)} ends early (file truncated)")
                data = left + data
                whole = len(data) - len(data) % rs
                left = data[whole:]
                pending.append(data[:whole])
                have += whole // rs
                if have >= target:
                    yield emit(b"".join(pending))
                    pending, have = [], 0
        if pending and have:
            yield emit(b"".join(pending))

    def blocks(self, names, block=None):
        block = block or BLOCK
        groups = {self.channels[n].locator[0] for n in names}
        if len(groups) == 1:
            gi = groups.pop()
            layout = self._direct(gi, [self.channels[n].locator[1] for n in names])
            if layout is not None:
                start = 0
                for values in self._iter_direct(gi, layout, block):
                    yield start, {n: values[:, j] for j, n in enumerate(names)}
                    start += values.shape[0]
                return
        yield from super().blocks(names, block)

    def base(self, key: str) -> TimeBase:
        if key not in self.bases:
            gi = int(key[5:])
            master = self._masters.get(gi)
            if master is None:
                raise ExchangeError(f"{self.path}: channel group {gi} has no master (time) channel")
            layout = self._direct(gi, [master])
            if layout is not None:
                t = np.concatenate([v[:, 0] for v in self._iter_direct(gi, layout, BLOCK)])
            else:
                t = np.asarray(self.mdf.get_master(gi), dtype=np.float64)
            name = self.mdf.groups[gi].channels[master].name
            self.bases[key] = uniform_base(self.path, key, f"master channel {name!r} of channel group {gi}", t)
        return self.bases[key]

    def read(self, names):
        out = {}
        for n in names:
            gi, ci = self.channels[n].locator
            try:
                sig = self.mdf.get(n, group=gi, index=ci)
                x = np.asarray(sig.samples)
            except Exception as err:
                raise ExchangeError(f"{self.path}: channel {n!r}: cannot read: {' '.join(str(err).split())}") from None
            if x.dtype.kind not in "iuf" or x.ndim != 1:
                raise ExchangeError(f"{self.path}: channel {n!r}: not a numeric 1-D channel ({x.dtype})")
            out[n] = x.astype(np.float64)
        return out


def _mdf_text(comment) -> str:
    """Plain text of an MDF4 comment (asammdf gives XML <TX> for some)."""
    if comment is None:
        return ""
    text = str(comment).strip()
    if text.startswith("<"):
        import re
        m = re.search(r"<TX>(.*?)</TX>", text, re.S)
        text = m.group(1).strip() if m else ""
    return text


class CsvSource(Source):
    format = "CSV"

    def __init__(self, path: Path, imap: ImportMap):
        super().__init__(path)
        import csv
        import re
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:
                first = f.readline()
        except UnicodeDecodeError:
            with open(path, newline="", encoding="cp1252") as f:
                first = f.readline()
        except OSError as err:
            raise ExchangeError(f"{path}: cannot read: {err.strerror or err}") from None
        if not first.strip():
            raise ExchangeError(f"{path}: empty file (a header line with the channel names comes first)")
        self.delimiter = max([",", ";", "\t"], key=first.count)
        header = next(csv.reader([first], delimiter=self.delimiter))
        self.columns: list[str] = []
        for i, cell in enumerate(header):
            cell = cell.strip()
            m = re.fullmatch(r"(.*?)\s*[\[(]([^\])]*)[\])]", cell)
            name, unit = (m.group(1).strip(), m.group(2).strip()) if m else (cell, "")
            if not name:
                raise ExchangeError(f"{path}: line 1, column {i + 1}: empty channel name")
            self.columns.append(name)
            self._add(SourceChannel(name, unit, "csv", locator=i), f"column {i + 1}")
        tname = imap.time
        if tname is None:
            tname = next((c for c in self.columns if c.lower() in ("time", "t", "zeit")), None)
        self.time_column = tname
        self._data = None
        self._imap = imap

    def _where(self, ch):
        return f"column {ch.locator + 1}"

    def _load(self) -> dict[int, np.ndarray]:
        """The time column and every column the map names, read in one chunked pass (memory:
        8 bytes per sample of those columns only)."""
        if self._data is None:
            import pandas as pd
            refs = [v for comps in self._imap.wheels.values() for v in comps.values()]
            refs += list(self._imap.imu.values()) + [self.time_column]
            cols = sorted({self.channels[r].locator for r in refs
                           if isinstance(r, str) and r in self.channels and r not in self.duplicates})
            parts: dict[int, list[np.ndarray]] = {i: [] for i in cols}
            row = 0
            try:
                reader = pd.read_csv(self.path, sep=self.delimiter, header=None, skiprows=1,
                                     usecols=cols or [0], engine="c", skipinitialspace=True,
                                     float_precision="round_trip", keep_default_na=False,
                                     encoding_errors="replace", chunksize=1 << 18)
                for chunk in reader:
                    for i in cols:
                        parts[i].append(self._numbers(chunk[i], i, row))
                    row += len(chunk)
            except ExchangeError:
                raise
            except Exception as err:
                raise ExchangeError(f"{self.path}: cannot parse as CSV: {' '.join(str(err).split())}") from None
            self._rows = row
            self._data = {}
            for i in cols:            # one column's pieces at a time: no second copy of all
                v = parts.pop(i)
                self._data[i] = np.concatenate(v) if v else np.empty(0)
                del v
        return self._data

    def _numbers(self, raw, i: int, row0: int) -> np.ndarray:
        import pandas as pd
        if raw.dtype.kind in "iuf":        # parsed as numbers by the C parser (exact: round_trip)
            x = raw.to_numpy(dtype=np.float64)
        else:                              # some cell is not a number: find it
            x = pd.to_numeric(raw.astype(str).str.strip(), errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            k = int(bad[0])
            raise ExchangeError(f"{self.path}: line {row0 + k + 2}, column {self.columns[i]!r}: "
                                f"{raw.iloc[k]!r} is not a finite number")
        return x

    def column(self, i: int) -> np.ndarray:
        return self._load()[i]

    def base(self, key: str) -> TimeBase:
        if key not in self.bases:
            imap = self._imap
            if self.time_column is not None:
                if imap.rate is not None:
                    raise ExchangeError(f"{imap.path}: rate: given, but the CSV has a time column "
                                        f"{self.time_column!r}; give one of the two")
                ch = self.channel(self.time_column, "time")
                unit = imap.units.get(ch.name, ch.unit) or "s"
                try:
                    f, _ = si_factor(unit, "time", where=f"{self.path}: time column {ch.name!r}")
                except UnitError as err:
                    raise ExchangeError(str(err)) from None
                t = self.column(ch.locator) * f
                self.bases[key] = uniform_base(self.path, key, f"time column {ch.name!r}", t)
            elif imap.rate is not None:
                self._load()
                n = self._rows
                self.bases[key] = TimeBase(key, 0.0, 1.0 / imap.rate, n, f"rate {imap.rate:g} Hz of the map")
            else:
                raise ExchangeError(f"{self.path}: no time column (named 'time' or given as time: in "
                                    f"the map) and no rate: in the map {imap.path}")
        return self.bases[key]

    def read(self, names):
        return {n: self.column(self.channels[n].locator) for n in names}


def open_source(path: Path, imap: ImportMap) -> Source:
    suffix = path.suffix.lower()
    if suffix in RPC_SUFFIXES:
        return Rpc3Source(path)
    if suffix in MDF_SUFFIXES:
        return Mdf4Source(path)
    if suffix in CSV_SUFFIXES:
        return CsvSource(path, imap)
    raise ExchangeError(f"{path}: unknown file type {suffix or '(none)'!r} (RPC III: "
                        f"{' '.join(RPC_SUFFIXES)}; MDF4: {' '.join(MDF_SUFFIXES)}; CSV: .csv)")


def _base_of(source: Source, key: str) -> TimeBase:
    return source.base(key) if hasattr(source, "base") else source.bases[key]


# --------------------------------------------------------------------------------------------
# writing the sensor topics: io.sensors' batched writers (the package's one sensor writer)
# --------------------------------------------------------------------------------------------
def write_joint_states(bw, rec: JointRecord) -> None:
    """``/spindle/joint_states``: :func:`roadcalc_ros.io.sensors.write_joint_states`."""
    from roadcalc_ros.io.sensors import write_joint_states as write
    write(bw, rec)


def write_imu(bw, rec: ImuRecord) -> None:
    """``/chassis/imu`` (frame imu_link, no orientation): :func:`roadcalc_ros.io.sensors.write_imu`."""
    from roadcalc_ros.io.sensors import write_imu as write
    write(bw, rec)


def write_wrench_block(bw, wheel: str, t, wrench) -> None:
    """``/spindle/<w>/wrench``, batched (same bytes as BagWriter.append_wrenches)."""
    from roadcalc_ros.io.bags import WRENCH_TYPE, wrench_topic
    from roadcalc_ros.io.msgbatch import write_messages
    T = bw._store.types
    WS, Wr, V = T[WRENCH_TYPE], T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/Vector3"]
    frame = f"{wheel}_spindle"

    def build(stamp, r):
        return WS(header=bw._header(stamp, frame),
                  wrench=Wr(force=V(x=r[0], y=r[1], z=r[2]), torque=V(x=r[3], y=r[4], z=r[5])))

    write_messages(bw, wrench_topic(wheel), WRENCH_TYPE, t, wrench, build)


# --------------------------------------------------------------------------------------------
# import
# --------------------------------------------------------------------------------------------
@dataclass
class _Target:
    """One component of the output: where it comes from and how it becomes SI road axes."""
    key: str                   # "fl.Fz", "imu.ax"
    channel: str | None        # None: constant
    value: float = 0.0         # the constant [SI]
    factor: float = 1.0        # unit factor x map factor
    unit: str = ""
    assumed_si: bool = False


class _AngleRate:
    """Streaming unwrap of the wheel angles and, without an omega channel, their rate by the
    central difference (forward / backward at the drive's first / last sample). Without omega
    the last sample of each block waits for the next block's first."""

    def __init__(self, period: float):
        self.h = period
        self.raw = None         # the file's (wrapped) angle of the last sample received
        self.turns = None       # whole turns added to it
        self.held = None        # (t, angle) received, not yet emitted
        self.prev = None        # angle of the last emitted sample

    def _unwrap(self, raw):
        """raw + 2 pi K, K the integer turns (a step over pi is a wrap): the same numbers
        whatever the blocks (np.unwrap's running sum of corrections is not)."""
        ext = np.vstack([(raw[0] if self.raw is None else self.raw)[None, :], raw])
        d = np.diff(ext, axis=0)
        k = np.where(np.abs(d) > np.pi, -np.round(d / (2 * np.pi)), 0.0)
        turns = np.cumsum(k, axis=0) + (0.0 if self.turns is None else self.turns)
        self.raw, self.turns = raw[-1].copy(), turns[-1].copy()
        return raw + 2 * np.pi * turns

    def push(self, t, angle, omega):
        angle = self._unwrap(angle)
        if omega is not None:                       # measured rate: nothing to wait for
            return t, angle, omega
        if self.held is not None:
            t = np.concatenate([self.held[0], t])
            angle = np.vstack([self.held[1], angle])
        emit = t.shape[0] - 1
        if emit <= 0:
            self.held = (t, angle)
            return None
        first = angle[0:1] if self.prev is None else self.prev[None, :]
        left = np.vstack([first, angle[:emit - 1]])
        rate = (angle[1:emit + 1] - left) / (2.0 * self.h)
        if self.prev is None:
            rate[0] = (angle[1] - angle[0]) / self.h
        self.prev = angle[emit - 1].copy()
        self.held = (t[emit:], angle[emit:])
        return t[:emit], angle[:emit], rate

    def flush(self):
        if self.held is None:
            return None
        t, angle = self.held
        self.held = None
        rate = np.zeros_like(angle) if self.prev is None else (angle - self.prev[None, :]) / self.h
        return t, angle, rate


def _resolve(source: Source, imap: ImportMap) -> dict[str, _Target]:
    targets: dict[str, _Target] = {}
    items = [(f"{w}.{c}", v) for w, comps in imap.wheels.items() for c, v in comps.items()]
    items += [(f"imu.{c}", v) for c, v in imap.imu.items()]
    for key, ref in items:
        comp = key.split(".")[1]
        if isinstance(ref, float):
            targets[key] = _Target(key, None, value=ref)
            continue
        where = f"wheels.{key}" if not key.startswith("imu.") else key
        ch = source.channel(ref, where)
        unit = imap.units.get(ch.name, ch.unit)
        try:
            f, assumed = si_factor(unit, DIMENSION[comp],
                                   where=f"{source.path}: channel {ch.name!r} (mapped to {where})")
        except UnitError as err:
            raise ExchangeError(str(err)) from None
        targets[key] = _Target(key, ch.name, factor=f * imap.factor.get(key, 1.0), unit=unit,
                               assumed_si=assumed)
    return targets


def _group_base(source, targets, keys, what) -> TimeBase | None:
    bases = {}
    for k in keys:
        t = targets[k]
        if t.channel is not None:
            b = source.channels[t.channel].base
            bases.setdefault(b, []).append(t.channel)
    if not bases:
        return None
    resolved = [(_base_of(source, b), chans) for b, chans in bases.items()]
    first, chans0 = resolved[0]
    for other, chans in resolved[1:]:
        if not other.same_as(first):
            raise ExchangeError(
                f"{source.path}: the {what} channels are on different time bases: {chans0[0]!r} "
                f"{1 / first.period:g} Hz x {first.n} ({first.origin}), {chans[0]!r} "
                f"{1 / other.period:g} Hz x {other.n} ({other.origin}); give --resample HZ to put "
                f"them on one grid")
    return first


def _columns(targets, keys, values: dict[str, np.ndarray], m: int) -> np.ndarray:
    out = np.empty((m, len(keys)))
    for j, k in enumerate(keys):
        t = targets[k]
        out[:, j] = t.value if t.channel is None else values[t.channel] * t.factor
    return out


def _check_finite(source, targets, keys, block, start):
    bad = ~np.isfinite(block)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        t = targets[keys[j]]
        raise ExchangeError(f"{source.path}: channel {t.channel!r} ({keys[j]}): value {block[i, j]} "
                            f"at sample {start + int(i)} is not finite")


class _Writer:
    """Writes the blocks of the three topic groups into an open BagWriter."""

    def __init__(self, bw, source, targets, imap):
        self.bw, self.source, self.targets, self.imap = bw, source, targets, imap
        self.wheels = [w for w in WHEELS if w in imap.wheels]
        self.load_keys = {w: [f"{w}.{c}" for c in LOADS] for w in self.wheels}
        self.angle_keys = [f"{w}.angle" for w in WHEELS] if all(
            "angle" in imap.wheels.get(w, {}) for w in WHEELS) else []
        self.omega_keys = [f"{w}.omega" for w in WHEELS] if self.angle_keys and all(
            "omega" in imap.wheels[w] for w in WHEELS) else []
        if self.angle_keys and not self.omega_keys and any("omega" in imap.wheels[w] for w in WHEELS):
            w = next(w for w in WHEELS if "omega" not in imap.wheels[w])
            raise ExchangeError(f"{imap.path}: wheels.{w}.omega missing: give omega for all four "
                                f"wheels or for none (then the rate is the angle's difference)")
        self.imu_keys = [f"imu.{c}" for c in IMU_KEYS] if imap.imu else []
        self.counts = {"wrench": 0, "joint_states": 0, "imu": 0}

    def wrench(self, t, values, start):
        m = t.shape[0]
        for w in self.wheels:
            keys = self.load_keys[w]
            W = _columns(self.targets, keys, values, m)
            _check_finite(self.source, self.targets, keys, W, start)
            write_wrench_block(self.bw, w, t, W)
        self.counts["wrench"] += m

    def joints_start(self, period):
        self._ar = _AngleRate(period)

    def joints(self, t, values, start):
        m = t.shape[0]
        ang = _columns(self.targets, self.angle_keys, values, m)
        _check_finite(self.source, self.targets, self.angle_keys, ang, start)
        om = None
        if self.omega_keys:
            om = _columns(self.targets, self.omega_keys, values, m)
            _check_finite(self.source, self.targets, self.omega_keys, om, start)
        self._emit_joints(self._ar.push(t, ang, om))

    def joints_end(self):
        self._emit_joints(self._ar.flush())

    def _emit_joints(self, out):
        if out is None:
            return
        t, a, r = out
        write_joint_states(self.bw, JointRecord(t=t, angle=a, rate=r))
        self.counts["joint_states"] += t.shape[0]

    def imu(self, t, values, start):
        m = t.shape[0]
        X = _columns(self.targets, self.imu_keys, values, m)
        _check_finite(self.source, self.targets, self.imu_keys, X, start)
        write_imu(self.bw, ImuRecord(t=t, gyro=X[:, 3:], accel=X[:, :3]))
        self.counts["imu"] += m


def _resample(source, targets, keys_by_group, rate: float):
    """Every mapped channel onto one grid at ``rate`` [Hz]: resample_poly, then linear
    interpolation onto the common grid. Returns (TimeBase, {channel: values}, how)."""
    from scipy.signal import resample_poly
    chans = sorted({t.channel for t in targets.values() if t.channel is not None})
    if not chans:
        raise ExchangeError(f"{source.path}: every mapped component is a constant: no time base")
    bases = {c: _base_of(source, source.channels[c].base) for c in chans}
    start = max(b.t0 for b in bases.values())
    end = min(b.t0 + (b.n - 1) * b.period for b in bases.values())
    n = int(math.floor((end - start) * rate * (1 + 1e-12))) + 1
    if end < start or n < 2:
        raise ExchangeError(f"{source.path}: the mapped channels do not overlap in time "
                            f"(latest start {start:g} s, earliest end {end:g} s)")
    grid = TimeBase("resampled", start, 1.0 / rate, n, f"resampled to {rate:g} Hz")
    tg = grid.times()
    out, ratios = {}, {}
    by_base: dict[str, list[str]] = {}
    for c in chans:
        by_base.setdefault(source.channels[c].base, []).append(c)
    for bkey, names in by_base.items():
        b = _base_of(source, bkey)
        ratio = Fraction(rate * b.period).limit_denominator(10000)
        if abs(float(ratio) - rate * b.period) > 1e-9 * rate * b.period:
            raise ExchangeError(f"{source.path}: cannot resample {1 / b.period:g} Hz ({names[0]!r}) to "
                                f"{rate:g} Hz by a ratio of integers up to 10000")
        up, down = ratio.numerator, ratio.denominator
        ratios[bkey] = f"{1 / b.period:g} Hz -> {rate:g} Hz (up {up}, down {down})"
        data = source.read(names)
        for c in names:
            x = data[c]
            bad = np.flatnonzero(~np.isfinite(x))
            if bad.size:
                raise ExchangeError(f"{source.path}: channel {c!r}: value at sample {int(bad[0])} is not finite")
            y = resample_poly(x, up, down) if (up, down) != (1, 1) else x
            ty = b.t0 + np.arange(y.shape[0]) * (b.period * down / up)
            out[c] = np.interp(tg, ty, y)
    how = ("scipy.signal.resample_poly (polyphase FIR, Kaiser window beta 5) per time base: "
           + "; ".join(ratios.values()) + f"; then linear interpolation onto {n} samples from {start:g} s")
    return grid, out, how


def _tmp_dir(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))


def _check_output(inp: Path, out: Path, overwrite: bool, *, is_bag: bool, extra=()) -> None:
    """Input protection of io.outputs (equal / inside / containing, symlinks and .. resolved;
    --overwrite replaces only a bag, a roadcalc output directory or a regular file)."""
    from roadcalc_ros.io.outputs import OutputError, check_output
    try:
        check_output(out, [inp, *extra], overwrite=overwrite)
    except OutputError as exc:
        raise ExchangeError(str(exc)) from None
    if not is_bag and out.is_dir():
        raise ExchangeError(f"{out}: exists and is a directory; not replaced")


def import_file(path, output, map_path, *, resample: float | None = None,
                overwrite: bool = False) -> dict:
    """``roadcalc import`` as a function; returns a summary dict (see the module docstring)."""
    from roadcalc_ros.io.bags import BagError, BagWriter
    wall0 = time.perf_counter()
    path, out = Path(path), Path(output)
    if not path.is_file():
        raise ExchangeError(f"{path}: input file not found" if not path.exists() else f"{path}: not a file")
    if resample is not None and not (math.isfinite(resample) and resample > 0):
        raise ExchangeError(f"--resample {resample!r}: must be a sample rate > 0 [Hz]")
    _check_output(path, out, overwrite, is_bag=True, extra=(map_path,))
    imap = load_map(map_path)
    source = open_source(path, imap)
    targets = _resolve(source, imap)
    wr_keys = [f"{w}.{c}" for w in WHEELS if w in imap.wheels for c in LOADS]
    tmp = _tmp_dir(out)
    try:
        tmp_bag = tmp / out.name
        with BagWriter(tmp_bag) as bw:
            writer = _Writer(bw, source, targets, imap)
            groups = [("wrench", wr_keys, writer.wrench),
                      ("joint_states", writer.angle_keys + writer.omega_keys, writer.joints),
                      ("imu", writer.imu_keys, writer.imu)]
            groups = [g for g in groups if g[1]]
            how = None
            bases: dict[str, TimeBase] = {}
            if resample is None:
                for name, keys, _ in groups:
                    b = _group_base(source, targets, keys, name.replace("_", " "))
                    if b is not None:
                        bases[name] = b
                if "wrench" not in bases:
                    if not bases:
                        raise ExchangeError(f"{imap.path}: every mapped component is a constant: no time base")
                    bases["wrench"] = next(iter(bases.values()))
                for name, _, _ in groups:
                    bases.setdefault(name, bases["wrench"])
                _stream(source, targets, groups, bases, writer)
            else:
                grid, data, how = _resample(source, targets, groups, resample)
                for name, _, _ in groups:
                    bases[name] = grid
                _write_arrays(grid, data, groups, writer)
            record = {
                "source": str(path), "format": source.format, "map": imap.raw,
                "channels": {k: ({"constant": t.value} if t.channel is None else
                                 {"channel": t.channel, "unit": t.unit, "factor": t.factor,
                                  "unit_assumed_si": t.assumed_si}) for k, t in targets.items()},
                "time_bases": {k: b.describe() for k, b in bases.items()},
                "resampled": how, "messages": writer.counts,
            }
            bw._writer.set_custom_data(IMPORT_KEY, json.dumps(record, sort_keys=True, default=str))
            for k, v in source.meta.items():
                bw._writer.set_custom_data(k, v)
        _move_into_place(tmp_bag, out, overwrite)
    except BagError as err:
        raise ExchangeError(str(err).replace(str(tmp_bag), str(out))) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - wall0
    b = bases["wrench"]
    return {"input": str(path), "format": source.format, "output": str(out),
            "samples": b.n, "rate": 1.0 / b.period, "duration": b.n * b.period, "wall": wall,
            "wheels": writer.wheels, "messages": writer.counts, "resampled": how,
            "jitter": max(x.jitter for x in bases.values()),
            "assumed_si": sorted({t.channel for t in targets.values() if t.assumed_si}),
            "channels": len(source.channels)}


def _stream(source, targets, groups, bases, writer) -> None:
    """Write each topic group from its time base, block by block; groups sharing one base
    (always so for RPC III) are read in one pass."""
    by_base: dict[int, list] = {}
    order = []
    for g in groups:
        b = bases[g[0]]
        key = next((k for k in order if bases[by_base[k][0][0]].same_as(b)), None)
        if key is None:
            key = len(order)
            order.append(key)
            by_base[key] = []
        by_base[key].append(g)
    for key in order:
        gs = by_base[key]
        base = bases[gs[0][0]]
        names = sorted({targets[k].channel for _, keys, _ in gs for k in keys
                        if targets[k].channel is not None})
        for name, _, _ in gs:
            if name == "joint_states":
                writer.joints_start(base.period)
        if names:
            it = source.blocks(names)
        else:   # constants only: blocks of the base's length
            it = ((s, {}) for s in range(0, base.n, BLOCK))
        for start, values in it:
            m = next(iter(values.values())).shape[0] if values else min(BLOCK, base.n - start)
            t = base.times(start, start + m)
            for _, _, fn in gs:
                fn(t, values, start)
        if any(name == "joint_states" for name, _, _ in gs):
            writer.joints_end()


def _write_arrays(grid: TimeBase, data, groups, writer) -> None:
    for name, _, _ in groups:
        if name == "joint_states":
            writer.joints_start(grid.period)
    for start in range(0, grid.n, BLOCK):
        stop = min(grid.n, start + BLOCK)
        t = grid.times(start, stop)
        values = {k: v[start:stop] for k, v in data.items()}
        for _, _, fn in groups:
            fn(t, values, start)
    if any(name == "joint_states" for name, _, _ in groups):
        writer.joints_end()


def _move_into_place(tmp_bag: Path, out: Path, overwrite: bool) -> None:
    if out.exists():
        if not overwrite:
            raise ExchangeError(f"{out}: output exists (use --overwrite to replace it)")
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    tmp_bag.rename(out)


# --------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------
@dataclass
class _Series:
    topic: str
    t: np.ndarray
    names: list[str]
    units: list[str]
    values: np.ndarray          # (n, k)
    comment: str


def _unit(dim: str) -> str:
    return SI_UNIT[dim]


def exportable_topics() -> list[str]:
    from roadcalc_ros.io.bags import profile_topic, state_topic, wrench_topic
    out = []
    for w in WHEELS:
        out += [wrench_topic(w), profile_topic(w), state_topic(w)]
    return out + [JOINT_TOPIC, IMU_TOPIC]


def _collect(bag: Path, topics: list[str] | None) -> list[_Series]:
    from roadcalc_ros.io.bags import profile_topic, read_drive, state_topic, wrench_topic
    from roadcalc_ros.io.truth import bag_topics
    present = bag_topics(bag)
    if topics is None:
        topics = [wrench_topic(w) for w in WHEELS if wrench_topic(w) in present]
        topics += [profile_topic(w) for w in WHEELS if profile_topic(w) in present]
        if not topics:
            raise ExchangeError(f"{bag}: no /spindle/<w>/wrench or /road/<w>/profile topics to export "
                                f"(topics: {', '.join(sorted(present)) or 'none'}); name them with --topics")
    allowed = exportable_topics()
    for tp in topics:
        if tp not in allowed:
            raise ExchangeError(f"--topics {tp}: not exportable (exportable: {', '.join(allowed)})")
        if tp not in present:
            raise ExchangeError(f"{bag}: topic {tp} not in the bag (topics: {', '.join(sorted(present))})")
    series: list[_Series] = []
    drive_topics = [tp for tp in topics if tp not in (JOINT_TOPIC, IMU_TOPIC)]
    if drive_topics:
        drive = read_drive(bag, require_wrench=False)
        for w in WHEELS:
            if wrench_topic(w) in topics:
                if drive.wrench is None:
                    raise ExchangeError(f"{bag}: topic {wrench_topic(w)} not readable as a drive")
                series.append(_Series(wrench_topic(w), drive.t, [f"{w}_{c}" for c in LOADS],
                                      [_unit("force")] * 3 + [_unit("moment")] * 3, drive.wrench[w],
                                      f"spindle load of wheel {w} (tire on spindle, road axes)"))
        vec_units = [_unit("length")] * 3 + [_unit("angle")] * 3
        for w in WHEELS:
            if profile_topic(w) in topics:
                series.append(_Series(profile_topic(w), drive.t,
                                      [f"{w}_u{c}" for c in ("x", "y", "z", "rx", "ry", "rz")],
                                      vec_units, drive.profiles[w], f"virtual road profile u of wheel {w}"))
        for w in WHEELS:
            if state_topic(w) in topics:
                p, v, a = drive.states[w]
                comps = ("x", "y", "z", "rx", "ry", "rz")
                names = ([f"{w}_{c}" for c in comps] + [f"{w}_v{c}" for c in comps]
                         + [f"{w}_a{c}" for c in comps])
                units = (vec_units + [_unit("velocity")] * 3 + [_unit("angular_velocity")] * 3
                         + [_unit("acceleration")] * 3 + [_unit("angular_acceleration")] * 3)
                series.append(_Series(state_topic(w), drive.t, names, units, np.hstack([p, v, a]),
                                      f"spindle motion of wheel {w} (position, velocity, acceleration)"))
    if JOINT_TOPIC in topics:
        series.append(_read_joints(bag))
    if IMU_TOPIC in topics:
        series.append(_read_imu(bag))
    return series


def _read_joints(bag) -> _Series:
    from roadcalc_ros.io.bags import read_topic_arrays
    t, f = read_topic_arrays(bag, JOINT_TOPIC, msgtype=JOINT_TYPE)
    names = f.get("name")
    if isinstance(names, list) or names is None or np.ndim(names) != 2 or names.shape[1] != 4:
        raise ExchangeError(f"{bag}: topic {JOINT_TOPIC}: every message must name the four wheels")
    first = [str(x) for x in names[0]]
    if sorted(first) != sorted(WHEELS) or not (names == names[0]).all():
        raise ExchangeError(f"{bag}: topic {JOINT_TOPIC}: names {first} must be fl fr rl rr in one order")
    order = [first.index(w) for w in WHEELS]
    pos, vel = np.asarray(f["position"])[:, order], np.asarray(f["velocity"])[:, order]
    return _Series(JOINT_TOPIC, t, [f"{w}_angle" for w in WHEELS] + [f"{w}_omega" for w in WHEELS],
                   [_unit("angle")] * 4 + [_unit("angular_velocity")] * 4, np.hstack([pos, vel]),
                   "wheel spin angle and rate (encoders)")


def _read_imu(bag) -> _Series:
    from roadcalc_ros.io.bags import read_topic_arrays
    t, f = read_topic_arrays(bag, IMU_TOPIC, msgtype=IMU_TYPE)
    cols = [f[f"linear_acceleration.{c}"] for c in "xyz"] + [f[f"angular_velocity.{c}"] for c in "xyz"]
    return _Series(IMU_TOPIC, t, [f"imu_{c}" for c in IMU_KEYS],
                   [_unit("acceleration")] * 3 + [_unit("angular_velocity")] * 3,
                   np.column_stack(cols), "chassis IMU, imu_link axes (specific force, rate)")


def _one_base(bag, series: list[_Series], fmt: str) -> tuple[np.ndarray, float]:
    t = series[0].t
    for s in series[1:]:
        if s.t.shape != t.shape or np.abs(s.t - t).max() > 1e-9:
            raise ExchangeError(f"{bag}: {fmt} holds one time base: {s.topic} ({s.t.shape[0]} samples) "
                                f"and {series[0].topic} ({t.shape[0]}) differ; export them to separate "
                                f"files or to .mf4")
    if t.shape[0] < 2:
        raise ExchangeError(f"{bag}: {series[0].topic}: {t.shape[0]} sample(s), a time series needs 2")
    period = float((t[-1] - t[0]) / (t.shape[0] - 1))
    dev = np.abs(t - (t[0] + np.arange(t.shape[0]) * period)).max()
    if dev > 1e-6 * period + 1e-9:
        raise ExchangeError(f"{bag}: {series[0].topic}: stamps not uniform (off the grid by {dev:.3g} s); "
                            f"{fmt} needs one sample period")
    return t, period


def export_bag(bag, output, *, topics=None, float32: bool = False, overwrite: bool = False) -> dict:
    """``roadcalc export`` as a function; returns a summary dict."""
    wall0 = time.perf_counter()
    bag, out = Path(bag), Path(output)
    _check_output(bag, out, overwrite, is_bag=False)
    suffix = out.suffix.lower()
    if suffix not in RPC_SUFFIXES + MDF_SUFFIXES + CSV_SUFFIXES:
        raise ExchangeError(f"{out}: unknown output type {suffix or '(none)'!r} (RPC III: "
                            f"{' '.join(RPC_SUFFIXES)}; MDF4: .mf4; CSV: .csv)")
    if float32 and suffix not in RPC_SUFFIXES:
        raise ExchangeError(f"--float: only for RPC III output ({out.suffix} is float64 anyway)")
    series = _collect(bag, list(topics) if topics else None)
    names = [n for s in series for n in s.names]
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=".tmp" + out.suffix, dir=out.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    info: dict[str, Any] = {}
    try:
        if suffix in RPC_SUFFIXES:
            info = _write_rpc(bag, tmp, series, float32)
        elif suffix in MDF_SUFFIXES:
            info = _write_mdf(bag, tmp, series)
        else:
            info = _write_csv(bag, tmp, series)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)      # mkstemp made it private
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    n = max(s.t.shape[0] for s in series)
    return {"input": str(bag), "output": str(out), "channels": len(names), "samples": n,
            "topics": [s.topic for s in series], "wall": time.perf_counter() - wall0, **info}


def _write_rpc(bag, tmp: Path, series: list[_Series], float32: bool) -> dict:
    from roadcalc_ros.io.rpc3 import Rpc3Error, write_rpc3
    t, period = _one_base(bag, series, "RPC III")
    data = np.hstack([s.values for s in series])
    names = [n for s in series for n in s.names]
    units = [u for s in series for u in s.units]
    try:
        write_rpc3(tmp, names, units, data, period, float32=float32, t0=float(t[0]),
                   params={"OPERATION": "roadcalc export", "PARENT_1": bag.name[:96]})
    except Rpc3Error as err:
        raise ExchangeError(str(err).replace(str(tmp), "RPC III output")) from None
    return {"format": "RPC III " + ("FLOATING_POINT" if float32 else "SHORT_INTEGER"),
            "rate": 1.0 / period}


def _write_mdf(bag, tmp: Path, series: list[_Series]) -> dict:
    from asammdf import MDF, Signal
    mdf = MDF(version="4.10")
    groups: list[list[_Series]] = []
    for s in series:
        for g in groups:
            if g[0].t.shape == s.t.shape and np.array_equal(g[0].t, s.t):
                g.append(s)
                break
        else:
            groups.append([s])
    for g in groups:
        sigs = [Signal(samples=np.ascontiguousarray(s.values[:, j]), timestamps=s.t, name=name,
                       unit=unit, comment=f"{s.comment}; bag topic {s.topic}")
                for s in g for j, (name, unit) in enumerate(zip(s.names, s.units))]
        mdf.append(sigs, comment=", ".join(s.topic for s in g))
    mdf.header.comment = f"roadcalc export of {bag}"
    mdf.save(str(tmp), overwrite=True)
    mdf.close()
    return {"format": "MDF4", "groups": len(groups)}


def _write_csv(bag, tmp: Path, series: list[_Series]) -> dict:
    t, period = _one_base(bag, series, "CSV")
    data = np.hstack([t[:, None]] + [s.values for s in series])
    header = ",".join(["time [s]"] + [f"{n} [{u}]" for s in series for n, u in zip(s.names, s.units)])
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(header + "\n")
        for start in range(0, data.shape[0], BLOCK):
            np.savetxt(f, data[start:start + BLOCK], fmt="%.17g", delimiter=",")
    return {"format": "CSV", "rate": 1.0 / period}
