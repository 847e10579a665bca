"""Ground truth of a virtual measurement in a bag: the ``/truth/...`` topics.

Layout (agreed in issue 4; documented with the shipped drives in ``bags/README.md``). One message
per sample, ``header.stamp`` = sample time, the same stamps as ``/spindle/<w>/wrench``; ``<w>`` is
one of fl, fr, rl, rr; road frame of DESIGN.md (x forward, y left, z up), SI units:

===============================  ===================================  ===========================
topic                            type                                 content
===============================  ===================================  ===========================
``/truth/chassis/state``         ``roadcalc_ros/msg/SpindleState``    ``wheel = "chassis"``,
                                                                      frame_id ``chassis``:
                                                                      position = CG pose
                                                                      [x, y, z, roll, pitch, yaw]
                                                                      (Cardan angles) [m, rad],
                                                                      velocity, acceleration =
                                                                      its 1st, 2nd time derivative
``/truth/<w>/state``             ``roadcalc_ros/msg/SpindleState``    true spindle motion (as
                                                                      step 1 outputs it), frame_id
                                                                      ``<w>_spindle``
``/truth/<w>/road``              ``geometry_msgs/msg/PointStamped``   x, y of the wheel centre,
                                                                      z = raw road height there
                                                                      [m], frame_id ``road``
``/truth/<w>/contact``           ``geometry_msgs/msg/PointStamped``   the tire's effective contact
                                                                      point [m], frame_id ``road``
``/truth/<w>/drive_torque``      ``geometry_msgs/msg/Vector3Stamped`` y = drive torque on the
                                                                      wheel [N m] (x = z = 0),
                                                                      frame_id ``<w>_spindle``
``/truth/<w>/tire_state``        ``geometry_msgs/msg/Vector3Stamped`` x = relaxed slip ratio
                                                                      kappa' [-], y = relaxed slip
                                                                      angle alpha' [rad], z = tire
                                                                      normal load Fz [N] (0 in
                                                                      lift-off), frame_id
                                                                      ``<w>_spindle``
``/truth/<w>/wrench``            ``geometry_msgs/msg/WrenchStamped``  only when sensor noise or
                                                                      offset was added: the
                                                                      noise-free spindle load
                                                                      [N, N m]
``/truth/info``                  ``std_msgs/msg/String``              one message (log time = first
                                                                      sample): JSON of the
                                                                      measurement settings
===============================  ===================================  ===========================

Writing goes through :meth:`roadcalc_ros.io.bags.BagWriter.write_samples`, reading through
:func:`roadcalc_ros.io.bags.read_topic_arrays`; no rclpy. Errors are :class:`TruthError`
(a ``ValueError``) naming the field, topic and index.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, fields as dc_fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import (BagError, BagWriter, STATE_TYPE, WRENCH_TYPE, read_topic_arrays,
                                  read_topics_arrays)

__all__ = [
    "CHASSIS_TOPIC",
    "INFO_TOPIC",
    "PARTS",
    "POINT_TYPE",
    "STRING_TYPE",
    "Truth",
    "TruthError",
    "VECTOR_TYPE",
    "bag_topics",
    "read_truth",
    "read_truth_info",
    "truth_topic",
    "truth_topics",
    "write_truth",
]

POINT_TYPE = "geometry_msgs/msg/PointStamped"
VECTOR_TYPE = "geometry_msgs/msg/Vector3Stamped"
STRING_TYPE = "std_msgs/msg/String"
#: the chassis motion (SpindleState with wheel "chassis")
CHASSIS_TOPIC = "/truth/chassis/state"
#: one std_msgs/String holding the settings as JSON
INFO_TOPIC = "/truth/info"

#: per-wheel truth parts: name -> message type
_WHEEL_PARTS = {
    "state": STATE_TYPE,
    "road": POINT_TYPE,
    "contact": POINT_TYPE,
    "drive_torque": VECTOR_TYPE,
    "tire_state": VECTOR_TYPE,
    "wrench": WRENCH_TYPE,
}
#: parts :func:`read_truth` can read ("chassis" plus the per-wheel ones)
PARTS = ("chassis",) + tuple(_WHEEL_PARTS)


class TruthError(ValueError):
    """Ground truth of bad shape or value, or a bag whose truth topics are inconsistent."""


def truth_topic(wheel: str, part: str) -> str:
    """Topic of a wheel's truth part: ``/truth/<wheel>/<part>``.

    Parameters
    ----------
    wheel : str
        One of fl, fr, rl, rr.
    part : str
        One of state, road, contact, drive_torque, tire_state, wrench.
    """
    if wheel not in WHEELS:
        raise TruthError(f"truth_topic: wheel {wheel!r} not one of {WHEELS}")
    if part not in _WHEEL_PARTS:
        raise TruthError(f"truth_topic: part {part!r} not one of {tuple(_WHEEL_PARTS)}")
    return f"/truth/{wheel}/{part}"


def truth_topics(with_wrench: bool = False) -> dict[str, str]:
    """All truth topics a virtual measurement writes, with their message types.

    Parameters
    ----------
    with_wrench : bool
        Include ``/truth/<w>/wrench`` (written only when sensor noise/offset was added).

    Returns
    -------
    dict[str, str]
        topic -> message type, in writing order (chassis, then per part the four wheels, info).
    """
    out = {CHASSIS_TOPIC: STATE_TYPE}
    for part, msgtype in _WHEEL_PARTS.items():
        if part == "wrench" and not with_wrench:
            continue
        for w in WHEELS:
            out[truth_topic(w, part)] = msgtype
    out[INFO_TOPIC] = STRING_TYPE
    return out


@dataclass
class Truth:
    """Ground truth of a drive of n samples (arrays; wheel axis first, order fl, fr, rl, rr).

    Attributes
    ----------
    chassis_pose, chassis_velocity, chassis_acceleration : ndarray (n, 6)
        CG pose [x, y, z, roll, pitch, yaw] [m, rad] and its 1st, 2nd time derivatives.
    spindle_pos, spindle_vel, spindle_acc : ndarray (4, n, 6)
        Spindle motion (DESIGN.md 6-vector order) [m, rad] and derivatives.
    road_point : ndarray (4, n, 3)
        x, y of the wheel centre and the raw road height z under it [m].
    contact_point : ndarray (4, n, 3)
        The tire's effective contact point [m].
    drive_torque : ndarray (4, n)
        Drive torque on each wheel about its axis [N m] (0 on the front wheels).
    tire_state : ndarray (4, n, 2)
        Relaxed slip ratio kappa' [-] and slip angle alpha' [rad].
    wheel_load : ndarray (4, n)
        Tire normal load Fz [N] (0 while the wheel is lifted off).
    wrench_true : ndarray (4, n, 6) or None
        Noise-free spindle loads [N, N m] (None when the measured loads are noise-free).
    info : dict
        Settings of the measurement (JSON-serialisable), ``{}`` when unknown.

    Fields read with ``parts`` excluding them are None.
    """

    chassis_pose: np.ndarray | None = None
    chassis_velocity: np.ndarray | None = None
    chassis_acceleration: np.ndarray | None = None
    spindle_pos: np.ndarray | None = None
    spindle_vel: np.ndarray | None = None
    spindle_acc: np.ndarray | None = None
    road_point: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    drive_torque: np.ndarray | None = None
    tire_state: np.ndarray | None = None
    wheel_load: np.ndarray | None = None
    wrench_true: np.ndarray | None = None
    info: dict | None = None

    #: field -> shape with n as -1 (wheel-axis fields first)
    _SHAPES = {
        "chassis_pose": (-1, 6), "chassis_velocity": (-1, 6), "chassis_acceleration": (-1, 6),
        "spindle_pos": (4, -1, 6), "spindle_vel": (4, -1, 6), "spindle_acc": (4, -1, 6),
        "road_point": (4, -1, 3), "contact_point": (4, -1, 3), "drive_torque": (4, -1),
        "tire_state": (4, -1, 2), "wheel_load": (4, -1), "wrench_true": (4, -1, 6),
    }

    @classmethod
    def from_measurement(cls, result, drive_share=(0.0, 0.0, 0.5, 0.5), info=None) -> "Truth":
        """Truth of a :class:`roadcalc_ros.core.virtual.measure.MeasurementResult`.

        Parameters
        ----------
        result : MeasurementResult
            Its ``chassis_*``, ``spindle_*``, ``road_height`` (4, n), ``contact_point``,
            ``tire_state``, ``wheel_load``, ``drive_torque`` (n,) (total of the driver),
            ``wrench``/``wrench_true`` are used.
        drive_share : array_like (4,)
            Share of the total drive torque on each wheel (``VehicleModel.drive_share``).
        info : dict, optional
            Settings to store (default: none).

        Returns
        -------
        Truth
            ``wrench_true`` is set only when the measured loads differ from the true ones.
        """
        share = np.asarray(drive_share, dtype=float)
        if share.shape != (4,) or not np.all(np.isfinite(share)):
            raise TruthError(f"Truth.from_measurement: 'drive_share' must be 4 finite numbers, "
                             f"got {drive_share!r}")
        sp = np.asarray(result.spindle_pos, dtype=float)
        road_h = np.asarray(result.road_height, dtype=float)
        if road_h.shape != sp.shape[:2]:
            raise TruthError(f"Truth.from_measurement: 'road_height' must have shape "
                             f"{sp.shape[:2]}, got {road_h.shape}")
        road_point = np.concatenate((sp[:, :, :2], road_h[:, :, None]), axis=2)
        torque = share[:, None] * np.asarray(result.drive_torque, dtype=float)[None, :]
        wr_true = None
        if not np.array_equal(result.wrench, result.wrench_true):
            wr_true = np.asarray(result.wrench_true, dtype=float)
        truth = cls(chassis_pose=result.chassis_pose, chassis_velocity=result.chassis_velocity,
                    chassis_acceleration=result.chassis_acceleration, spindle_pos=sp,
                    spindle_vel=result.spindle_vel, spindle_acc=result.spindle_acc,
                    road_point=road_point, contact_point=result.contact_point,
                    drive_torque=torque, tire_state=result.tire_state,
                    wheel_load=result.wheel_load, wrench_true=wr_true, info=dict(info or {}))
        truth.validate()
        return truth

    @property
    def n(self) -> int:
        """Number of samples (from the first field present)."""
        for name, shape in self._SHAPES.items():
            a = getattr(self, name)
            if a is not None:
                return int(np.shape(a)[shape.index(-1)])
        return 0

    @property
    def road_height(self) -> np.ndarray | None:
        """Raw road height under each wheel centre (4, n) [m] (``road_point[..., 2]``)."""
        return None if self.road_point is None else self.road_point[:, :, 2]

    def validate(self, n: int | None = None) -> int:
        """Check shapes (one n for all fields present) and finiteness; converts to float arrays.

        Parameters
        ----------
        n : int, optional
            Required number of samples.

        Returns
        -------
        int
            n.

        Raises
        ------
        TruthError
            Naming the field and the first bad index.
        """
        for name, shape in self._SHAPES.items():
            a = getattr(self, name)
            if a is None:
                continue
            a = np.ascontiguousarray(a, dtype=float)
            if a.ndim != len(shape):
                raise TruthError(f"Truth: {name!r} must have {len(shape)} dimensions "
                                 f"{_shape_text(shape)}, got shape {a.shape}")
            if n is None:
                n = a.shape[shape.index(-1)]
            want = tuple(n if s == -1 else s for s in shape)
            if a.shape != want:
                raise TruthError(f"Truth: {name!r} must have shape {want}, got {a.shape}")
            bad = ~np.isfinite(a)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise TruthError(f"Truth: {name!r} not finite at index {idx} ({a[idx]})")
            setattr(self, name, a)
        if self.info is not None and not isinstance(self.info, Mapping):
            raise TruthError(f"Truth: 'info' must be a dict, got {type(self.info).__name__}")
        return 0 if n is None else int(n)


def _shape_text(shape):
    return "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ")"


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_truth(writer: BagWriter, t, truth: Truth) -> dict[str, int]:
    """Write the truth topics of a drive (see the module docstring for the layout).

    Parameters
    ----------
    writer : BagWriter
        An open writer (the same bag as the drive's ``/spindle/<w>/wrench``).
    t : array_like (n,)
        Sample times [s] (the wrench stamps).
    truth : Truth
        All fields except ``wrench_true`` and ``info`` must be set.

    Returns
    -------
    dict[str, int]
        Messages written per topic.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise TruthError(f"write_truth: 't' must have shape (n,), got {t.shape}")
    missing = [f.name for f in dc_fields(truth)
               if f.name not in ("wrench_true", "info") and getattr(truth, f.name) is None]
    if missing:
        raise TruthError(f"write_truth: truth field(s) {missing} missing")
    n = truth.validate(t.shape[0])
    counts: dict[str, int] = {}

    def put(topic, msgtype, fields):
        writer.write_samples(topic, msgtype, t, fields)
        counts[topic] = n

    # chassis motion as a SpindleState with wheel "chassis"
    put(CHASSIS_TOPIC, STATE_TYPE, {"header.frame_id": "chassis", "wheel": "chassis",
                                    "position": truth.chassis_pose,
                                    "velocity": truth.chassis_velocity,
                                    "acceleration": truth.chassis_acceleration})
    for j, w in enumerate(WHEELS):
        put(truth_topic(w, "state"), STATE_TYPE,
            {"header.frame_id": f"{w}_spindle", "wheel": w, "position": truth.spindle_pos[j],
             "velocity": truth.spindle_vel[j], "acceleration": truth.spindle_acc[j]})
    for part, arr in (("road", truth.road_point), ("contact", truth.contact_point)):
        for j, w in enumerate(WHEELS):
            put(truth_topic(w, part), POINT_TYPE,
                {"header.frame_id": "road", "point.x": arr[j, :, 0], "point.y": arr[j, :, 1],
                 "point.z": arr[j, :, 2]})
    for j, w in enumerate(WHEELS):
        put(truth_topic(w, "drive_torque"), VECTOR_TYPE,
            {"header.frame_id": f"{w}_spindle", "vector.y": truth.drive_torque[j]})
    for j, w in enumerate(WHEELS):
        put(truth_topic(w, "tire_state"), VECTOR_TYPE,
            {"header.frame_id": f"{w}_spindle", "vector.x": truth.tire_state[j, :, 0],
             "vector.y": truth.tire_state[j, :, 1], "vector.z": truth.wheel_load[j]})
    if truth.wrench_true is not None:
        for j, w in enumerate(WHEELS):
            wr = truth.wrench_true[j]
            put(truth_topic(w, "wrench"), WRENCH_TYPE,
                {"header.frame_id": f"{w}_spindle",
                 **{f"wrench.{g}.{c}": wr[:, 3 * a + i] for a, g in enumerate(("force", "torque"))
                    for i, c in enumerate("xyz")}})
    if n:
        text = json.dumps(truth.info or {}, sort_keys=True, default=_json_default)
        writer.write_samples(INFO_TOPIC, STRING_TYPE, t[:1], {"data": text})
        counts[INFO_TOPIC] = 1
    return counts


def bag_topics(path) -> dict[str, str]:
    """Topics of a bag and their message types (from its metadata, no messages read).

    Raises
    ------
    BagError
        Not a bag directory, or it cannot be opened.
    """
    from roadcalc_ros.io.bags import _open_reader, _topic_types

    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: not a bag directory (metadata.yaml missing)")
    reader = _open_reader(path)          # (shared inside bags.shared_readers)
    try:
        return _topic_types(reader)
    finally:
        reader.close()


def _read(path, topic, msgtype, ref_t, ref_topic, cache=None):
    """One truth topic's arrays; its stamps must equal the reference stamps."""
    if cache is not None and topic in cache:
        t, f = cache[topic]
    else:
        t, f = read_topic_arrays(path, topic, msgtype=msgtype)
    if ref_t is not None:
        if t.shape != ref_t.shape:
            raise TruthError(f"{path}: topic {topic} has {t.shape[0]} samples, {ref_topic} has "
                             f"{ref_t.shape[0]}: truth topics must share stamps")
        diff = t != ref_t
        if diff.any():
            i = int(np.argmax(diff))
            raise TruthError(f"{path}: topic {topic} sample {i}: stamp {t[i]:.9f} s differs from "
                             f"{ref_topic} ({ref_t[i]:.9f} s)")
    return t, f


def read_truth(path, parts=None) -> tuple[np.ndarray, Truth]:
    """Read the truth topics of a virtual measurement.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory.
    parts : iterable of str, optional
        Subset of ``chassis, state, road, contact, drive_torque, tire_state, wrench`` (default:
        all present; ``wrench`` is optional, the others required). Reading fewer parts is
        faster (each message is deserialised).

    Returns
    -------
    t : ndarray (n,)
        Stamps [s] (shared by all truth topics read).
    truth : Truth
        Fields of parts not read are None; ``info`` from ``/truth/info`` ({} when absent).

    Raises
    ------
    BagError
        Missing bag or topic, wrong message type, corrupt storage.
    TruthError
        Truth topics whose stamps differ, or a SpindleState whose ``wheel`` is not the topic's.
    """
    path = Path(path)
    present = bag_topics(path)
    if parts is None:
        wanted = [p for p in PARTS if p != "wrench" or truth_topic("fl", "wrench") in present]
    else:
        wanted = list(parts)
        for p in wanted:
            if p not in PARTS:
                raise TruthError(f"read_truth: unknown part {p!r} (parts: {', '.join(PARTS)})")
    truth = Truth()
    ref_t, ref_topic = None, ""
    # every wanted topic in one pass over the bag (types checked there)
    kinds = {"chassis": [(CHASSIS_TOPIC, STATE_TYPE)]}
    kinds.update({p: [(truth_topic(w, p), _WHEEL_PARTS[p]) for w in WHEELS] for p in _WHEEL_PARTS})
    need = {t: m for p in wanted for t, m in kinds[p] if t in present}  # missing: reported in order below
    cache = read_topics_arrays(path, list(need), msgtypes=need)

    def get(topic, msgtype):
        nonlocal ref_t, ref_topic
        t, f = _read(path, topic, msgtype, ref_t, ref_topic, cache)
        if ref_t is None:
            ref_t, ref_topic = t, topic
        return f

    def state(topic, who):
        f = get(topic, STATE_TYPE)
        bad = f["wheel"] != who
        if bad.any():
            i = int(np.argmax(bad))
            raise TruthError(f"{path}: topic {topic} sample {i}: wheel is {str(f['wheel'][i])!r}, "
                             f"expected {who!r}")
        return [_2d(f[k], 6) for k in ("position", "velocity", "acceleration")]

    if "chassis" in wanted:
        truth.chassis_pose, truth.chassis_velocity, truth.chassis_acceleration = state(
            CHASSIS_TOPIC, "chassis")
    if "state" in wanted:
        s = [state(truth_topic(w, "state"), w) for w in WHEELS]
        truth.spindle_pos, truth.spindle_vel, truth.spindle_acc = (
            np.stack([x[i] for x in s]) for i in range(3))
    for part, attr in (("road", "road_point"), ("contact", "contact_point")):
        if part in wanted:
            pts = [get(truth_topic(w, part), POINT_TYPE) for w in WHEELS]
            setattr(truth, attr, np.stack([np.column_stack([f[f"point.{c}"] for c in "xyz"])
                                           for f in pts]).astype(float))
    if "drive_torque" in wanted:
        truth.drive_torque = np.stack(
            [get(truth_topic(w, "drive_torque"), VECTOR_TYPE)["vector.y"] for w in WHEELS]
        ).astype(float)
    if "tire_state" in wanted:
        ts = [get(truth_topic(w, "tire_state"), VECTOR_TYPE) for w in WHEELS]
        truth.tire_state = np.stack([np.column_stack((f["vector.x"], f["vector.y"]))
                                     for f in ts]).astype(float)
        truth.wheel_load = np.stack([f["vector.z"] for f in ts]).astype(float)
    if "wrench" in wanted:
        wr = [get(truth_topic(w, "wrench"), WRENCH_TYPE) for w in WHEELS]
        truth.wrench_true = np.stack([
            np.column_stack([f[f"wrench.{g}.{c}"] for g in ("force", "torque") for c in "xyz"])
            for f in wr]).astype(float)
    truth.info = read_truth_info(path) if INFO_TOPIC in present else {}
    if ref_t is None:
        ref_t = np.empty(0)
    return ref_t, truth


def _2d(a, k):
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, k) if a.size else np.empty((0, k))


def read_truth_info(path) -> dict[str, Any]:
    """The settings stored in ``/truth/info`` (JSON) as a dict.

    Raises
    ------
    BagError
        The topic is missing.
    TruthError
        It does not hold exactly one JSON object.
    """
    _, f = read_topic_arrays(path, INFO_TOPIC, msgtype=STRING_TYPE)
    data = f["data"]
    if data.shape[0] != 1:
        raise TruthError(f"{path}: topic {INFO_TOPIC} holds {data.shape[0]} messages, expected 1")
    try:
        info = json.loads(str(data[0]))
    except ValueError as err:
        raise TruthError(f"{path}: topic {INFO_TOPIC}: not JSON: {err}") from None
    if not isinstance(info, dict):
        raise TruthError(f"{path}: topic {INFO_TOPIC}: expected a JSON object, got "
                         f"{type(info).__name__}")
    return info

