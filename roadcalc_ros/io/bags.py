"""Bag I/O: rosbag2 directories (metadata.yaml + MCAP, CDR) <-> numpy arrays.

No rclpy here: serialisation goes through a ``rosbags`` typestore (ROS 2 Kilted) in which the
package's own message types are registered from the ``msg/*.msg`` text (see :func:`find_msg_dir`);
it starts from the types of the package's bags (``io/rostypes.py``, rosbags' generated code of
them) and loads the rest of Kilted on the first look-up of another type (:func:`typestore`).

Bag layout (DESIGN.md, "Bags"); ``<w>`` is one of :data:`WHEELS`, one message per sample,
``header.stamp`` = sample time, ``header.frame_id`` = ``<w>_spindle``, the four wheels share stamps:

================================  =====================================  =========================
topic                             type                                   content
================================  =====================================  =========================
``/spindle/<w>/wrench``           ``geometry_msgs/msg/WrenchStamped``    spindle load [N, N m]
``/spindle/<w>/state``            ``roadcalc_ros/msg/SpindleState``      spindle pos, vel, acc
``/road/<w>/profile``             ``roadcalc_ros/msg/RoadProfile``       virtual road u_j [m, rad]
``/truth/...``                    any type in the typestore              written by
                                                                         :meth:`BagWriter.write_samples`
================================  =====================================  =========================

Stamps: a float time ``t`` [s] is stored as ``sec = floor(t)``, ``nanosec = round((t - sec) 1e9)``
(nearest nanosecond); the MCAP log time is the same instant in ns. Reading converts back to float
seconds (``sec + 1e-9 nanosec``), so a round trip is exact to 0.5 ns.

Partial output: :meth:`BagWriter.mark_partial` (and leaving the ``with`` block by an exception)
stores the reason in the bag's ``metadata.yaml`` under
``rosbag2_bagfile_information.custom_data["roadcalc_ros.partial"]``; :func:`read_drive` reports it
as :attr:`Drive.partial`. The bag itself is always finalised (valid, readable).

Integrity: the writer stores the CRC-32 of every MCAP chunk (rosbags alone writes 0, "none"), so
a corrupted chunk is reported on reading instead of returning altered values; every topic's
message count is checked against metadata.yaml.

Speed: the three per-sample types have a fixed CDR layout per topic (constant frame_id and
wheel strings, then float64 values), so they are encoded and decoded for a whole batch at once
with numpy from a template that the typestore serialised; each batch is verified against the
typestore (first and last message) and falls back to message-by-message serialisation when the
layout is not as assumed. Whole topics are read with numpy from the MCAP chunks and their message
index (:mod:`roadcalc_ros.io.mcapfast`; rosbags reads whatever that declines) and batches are
written as numpy-built MCAP records (:mod:`roadcalc_ros.io.mcapwrite`), the bytes of rosbags'
own ``write``; rosbags' metadata.yaml parse is memoised per text (:class:`_MemoYAML`).
``benchmarks/bench_bags.py`` measures it.

Errors: every failure to read or write raises :class:`BagError` (a ``ValueError``) whose message
names the file, the topic and the sample index where applicable.
"""
from __future__ import annotations

import functools
import os
import shutil
import struct
import sys
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from rosbags.interfaces import Nodetype
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.store import Typestore

__all__ = [
    "BagError",
    "BagWriter",
    "Drive",
    "PARTIAL_KEY",
    "PROFILE_TYPE",
    "STATE_TYPE",
    "WHEELS",
    "WRENCH_CHANNELS",
    "VECTOR_CHANNELS",
    "WRENCH_TYPE",
    "add_bag_file",
    "find_msg_dir",
    "profile_topic",
    "read_drive",
    "read_topic_arrays",
    "read_topics_arrays",
    "state_topic",
    "typestore",
    "wrench_topic",
]

from roadcalc_ros import WHEELS  # ("fl", "fr", "rl", "rr"), the order of every array

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
STATE_TYPE = "roadcalc_ros/msg/SpindleState"
PROFILE_TYPE = "roadcalc_ros/msg/RoadProfile"
#: custom_data key in metadata.yaml that marks a partial (interrupted) output bag
PARTIAL_KEY = "roadcalc_ros.partial"
#: channel names of a wrench 6-vector (force [N], torque [N m]) and of a motion 6-vector
WRENCH_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
VECTOR_CHANNELS = ("x", "y", "z", "rx", "ry", "rz")

_NS = 1_000_000_000
_PKG = "roadcalc_ros"
#: vectorised (template) CDR encode/decode of the fixed-layout per-sample types, verified
#: against the typestore; False serialises every message through the typestore (tests compare)
_FAST_PATH = True
#: relative tolerance of the uniform-sampling check (plus 1 ns for the rounding of the stamps)
UNIFORM_RTOL = 1e-6


class BagError(ValueError):
    """A bag cannot be read or written; the message names file, topic and sample index."""


def wrench_topic(wheel: str) -> str:
    """Topic of a wheel's spindle load: ``/spindle/<wheel>/wrench``."""
    return f"/spindle/{wheel}/wrench"


def state_topic(wheel: str) -> str:
    """Topic of a wheel's spindle motion: ``/spindle/<wheel>/state``."""
    return f"/spindle/{wheel}/state"


def profile_topic(wheel: str) -> str:
    """Topic of a wheel's virtual road profile: ``/road/<wheel>/profile``."""
    return f"/road/{wheel}/profile"


# --------------------------------------------------------------------------------------------
# typestore with the package's messages
# --------------------------------------------------------------------------------------------
def find_msg_dir() -> Path:
    """Directory that holds the package's ``*.msg`` files.

    Searched in order: ``$ROADCALC_MSG_DIR``; the source tree (``<repo>/msg`` next to the
    ``roadcalc_ros`` package); the installed share folders ``<prefix>/share/roadcalc_ros/msg`` for
    ``sys.prefix`` and every entry of ``$AMENT_PREFIX_PATH``.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    FileNotFoundError
        If none of them holds ``SpindleState.msg``; the message lists the places searched.
    """
    candidates: list[Path] = []
    if os.environ.get("ROADCALC_MSG_DIR"):
        candidates.append(Path(os.environ["ROADCALC_MSG_DIR"]))
    candidates.append(Path(__file__).resolve().parents[2] / "msg")
    prefixes = [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    candidates += [Path(p) / "share" / _PKG / "msg" for p in prefixes]
    for cand in candidates:
        if (cand / "SpindleState.msg").is_file():
            return cand
    raise FileNotFoundError(
        "roadcalc_ros message definitions not found (SpindleState.msg); searched: "
        + ", ".join(str(c) for c in candidates)
    )


#: the ROS 2 types of the package's bags (DESIGN.md: drive, sensors, truth, /roadcalc/invert,
#: guidance); io/rostypes.py holds them and every type inside them (scripts/gen_rostypes.py)
ROSTYPES_ROOTS = (WRENCH_TYPE, "nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu",
                  "sensor_msgs/msg/JointState", "std_msgs/msg/String",
                  "geometry_msgs/msg/PointStamped", "geometry_msgs/msg/Vector3Stamped",
                  "std_msgs/msg/Float64MultiArray")


def _rostypes_code() -> str:
    """The text of ``io/rostypes.py``: rosbags' generated code (as its own stores) of
    :data:`ROSTYPES_ROOTS` and the types they contain, from the ROS 2 Kilted store."""
    from rosbags.typesys.codegen import generate_python_code

    full = get_typestore(Stores.ROS2_KILTED)
    need: dict = {}

    def walk(name):
        if name not in need:
            need[name] = full.fielddefs[name]
            for _, desc in full.fielddefs[name][1]:
                sub = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
                if sub[0] == Nodetype.NAME:
                    walk(sub[1])

    for root in ROSTYPES_ROOTS:
        walk(root)
    head = ("# Generated by scripts/gen_rostypes.py from rosbags' ROS 2 Kilted store: the types of\n"
            "# roadcalc_ros.io.bags.ROSTYPES_ROOTS and every type inside them. Do not edit.\n")
    return head + generate_python_code(dict(sorted(need.items())))


class _Types(dict):
    """``fielddefs`` or ``types`` of :class:`_PackageStore`: a look-up of a type it lacks
    (``[]``, ``in``, ``get``) first loads every ROS 2 Kilted type into the store."""

    def __init__(self, store, items):
        super().__init__(items)
        self._store = store

    def __missing__(self, key):
        if self._store._load_kilted() and dict.__contains__(self, key):
            return dict.__getitem__(self, key)
        raise KeyError(key)

    def __contains__(self, key):
        return dict.__contains__(self, key) or (self._store._load_kilted()
                                                and dict.__contains__(self, key))

    def get(self, key, default=None):
        return self[key] if key in self else default


class _PackageStore(Typestore):
    """A rosbags typestore that holds the package's bag types (``io/rostypes.py``) and
    ``roadcalc_ros/msg/*`` at first and the whole ROS 2 Kilted store (163 types) once a type
    outside them is looked up: the same definitions as ``get_typestore(ROS2_KILTED)`` plus
    the package's, without importing those 0.1-0.4 s of generated modules for a drive."""

    def __init__(self):
        from roadcalc_ros.io import rostypes

        super().__init__(rostypes)
        self.fielddefs = _Types(self, self.fielddefs)
        self.types = _Types(self, self.types)
        self._kilted = None        # None: not loaded; False: not now (registering our own)
        self._lock = threading.Lock()

    def _load_kilted(self) -> bool:
        """Add every ROS 2 Kilted type not yet here; True when this call added them."""
        if self._kilted is not None:
            return False
        with self._lock:
            if self._kilted is not None:
                return False
            self._kilted = True
            full = get_typestore(Stores.ROS2_KILTED)
            for name, defs in full.fielddefs.items():
                if not dict.__contains__(self.fielddefs, name):
                    dict.__setitem__(self.fielddefs, name, defs)
                    dict.__setitem__(self.types, name, full.types[name])
            return True

    def register_own(self, types) -> None:
        """Register the package's ``roadcalc_ros/msg/*`` (a namespace ROS 2 does not use)
        without loading the Kilted store for the check of existing definitions."""
        self._kilted, was = False, self._kilted
        try:
            self.register(types)
        finally:
            self._kilted = was

    def get_msgdef(self, typename: str):
        """rosbags' message definition of ``typename`` with each of its 13 (de)serialisers
        generated on first use (:class:`_LazyMsgdef`) - rosbags generates them all (CDR both
        byte orders, ROS 1, the conversions): 2-6 ms a type, most of it never called here."""
        if typename not in self.cache:
            from rosbags.typesys.base import normalize_fieldname
            entries = [(normalize_fieldname(name), desc)
                       for name, desc in self.fielddefs[typename][1]]
            self.cache[typename] = _LazyMsgdef(self, typename, entries)
        return self.cache[typename]

    def hash_rihs01(self, typ: str) -> str:
        """rosbags' RIHS01 hash of ``typ``, memoised (a type's definition, and those inside
        it, never change once in the store: ``register`` refuses a different one)."""
        cache = self.__dict__.setdefault("_rihs01", {})
        if typ not in cache:
            cache[typ] = super().hash_rihs01(typ)
        return cache[typ]


class _LazyMsgdef:
    """``rosbags.interfaces.Msgdef`` (the same attributes) whose (de)serialisers are made by
    rosbags' generators when first used, as :meth:`Typestore.get_msgdef` makes them all."""

    def __init__(self, store, name, fields):
        self.name, self.fields, self.cls = name, fields, store.types[name]
        self._store = store

    def __getattr__(self, attr):            # a serialiser not made yet
        if attr.startswith("_"):
            raise AttributeError(attr)
        from rosbags.serde import cdr, ros1

        st, f, name = self._store, self.fields, self.name
        made = {
            "getsize_cdr": lambda: dict(zip(("getsize_cdr", "size_cdr"),
                                            cdr.generate_getsize_cdr(f, st))),
            "serialize_cdr_le": lambda: {attr: cdr.generate_serialize_cdr(f, st, "le")},
            "serialize_cdr_be": lambda: {attr: cdr.generate_serialize_cdr(f, st, "be")},
            "deserialize_cdr_le": lambda: {attr: cdr.generate_deserialize_cdr(f, st, "le")},
            "deserialize_cdr_be": lambda: {attr: cdr.generate_deserialize_cdr(f, st, "be")},
            "getsize_ros1": lambda: dict(zip(("getsize_ros1", "size_ros1"),
                                             ros1.generate_getsize_ros1(f, st))),
            "serialize_ros1": lambda: {attr: ros1.generate_serialize_ros1(f, st)},
            "deserialize_ros1": lambda: {attr: ros1.generate_deserialize_ros1(f, st)},
            "getsize_ros1_to_cdr": lambda: {attr: ros1.generate_ros1_to_cdr(f, name, st,
                                                                            copy=False)},
            "ros1_to_cdr": lambda: {attr: ros1.generate_ros1_to_cdr(f, name, st, copy=True)},
            "getsize_cdr_to_ros1": lambda: {attr: ros1.generate_cdr_to_ros1(f, name, st,
                                                                            copy=False)},
            "cdr_to_ros1": lambda: {attr: ros1.generate_cdr_to_ros1(f, name, st, copy=True)},
        }
        key = {"size_cdr": "getsize_cdr", "size_ros1": "getsize_ros1"}.get(attr, attr)
        if key not in made:
            raise AttributeError(attr)
        self.__dict__.update(made[key]())
        return self.__dict__[attr]


@functools.lru_cache(maxsize=1)
def typestore():
    """The shared ``rosbags`` typestore: ROS 2 Kilted plus ``roadcalc_ros/msg/*``
    (:class:`_PackageStore`: the Kilted types other than the package's bag types are loaded on
    their first look-up).

    Returns
    -------
    rosbags.typesys.store.Typestore
    """
    store = _PackageStore()
    types: dict = {}
    for path in sorted(find_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf8"), f"{_PKG}/msg/{path.stem}"))
    store.register_own(types)
    return store


_CONNECTION_DEFS: dict[tuple[int, str], tuple[str, str]] = {}


def connection_defs(store, msgtype: str) -> tuple[str, str]:
    """(message definition, RIHS01 hash) of ``msgtype`` as rosbags' ``add_connection`` makes
    them from the typestore ``store``, memoised (issue 12: ~1-2 ms a connection, twelve in
    the suite's recorder, at its first windows)."""
    key = (id(store), msgtype)
    defs = _CONNECTION_DEFS.get(key)
    if defs is None:
        defs = _CONNECTION_DEFS[key] = (store.generate_msgdef(msgtype, ros_version=2)[0],
                                        store.hash_rihs01(msgtype))
    return defs


def warm_bag_types(msgtypes) -> None:
    """Issue 12: what a :class:`BagWriter`'s first write of each of ``msgtypes`` builds once
    per process - the connection definitions (:func:`connection_defs`) and rosbags'
    serialiser of the type, generated at its first use - made beforehand (a recorder's
    warm-up thread, while it waits for its first window)."""
    import rosbags.rosbag2.storage_mcap as _mcap
    _mcap.version("rosbags")                    # (memoised: _memoise_mcap_version)
    _dump_plain([])                             # libyaml's emitter (rosbags' QoS lists)
    store = typestore()
    for msgtype in msgtypes:
        connection_defs(store, msgtype)
        try:
            store.serialize_cdr(_example_message(store, msgtype), msgtype)
        except Exception:       # (a type without a default: built at its first write)
            pass


def _example_message(store, msgtype: str):
    """A message of ``msgtype`` with every field zero / empty (rosbags' dataclasses)."""
    def value(kind, sub):
        if kind == 1:                                  # base type
            base = sub[0]
            return "" if base == "string" else False if base == "bool" else \
                0.0 if base.startswith("float") else 0
        if kind == 2:                                  # nested message
            return _example_message(store, sub)
        (ekind, esub), size = sub                      # array (size) or sequence (0)
        if ekind == 1 and esub[0] == "float64":
            return np.zeros(size)
        return [value(ekind, esub) for _ in range(size)] if kind == 3 else []

    return store.types[msgtype](**{name: value(*fdef)
                                   for name, fdef in store.fielddefs[msgtype][1]})


# --------------------------------------------------------------------------------------------
# rosbags' metadata.yaml parsing, memoised
# --------------------------------------------------------------------------------------------
class _MemoYAML:
    """ruamel's ``YAML(typ=...)`` as rosbags uses it, with ``load`` of a text memoised (a deep
    copy of the first result) and ``dump`` of plain data too (:meth:`dump`).  rosbags parses metadata.yaml, and each topic's QoS text again,
    on every open (about 0.07 s for a drive's 30 topics, pure-Python ruamel); one ``roadcalc
    invert`` opens its input some eight times.  The result is that of ruamel itself; an error
    is raised (and not memoised) as before."""

    _memo: dict = {}
    _MAX = 64

    def __init__(self, *args, **kwargs):
        self._args, self._kwargs = args, kwargs
        self._key = (args, tuple(sorted(kwargs.items())))
        self._real = None

    @property
    def _yaml(self):
        """ruamel's object, made on first need (its constructor globs ruamel's plug-in
        directory: 0.3 ms, some 90 times an invert where every load is memoised)."""
        if self._real is None:
            from ruamel.yaml import YAML
            self._real = YAML(*self._args, **self._kwargs)
            for name, value in self.__dict__.pop("_pending", {}).items():
                setattr(self._real, name, value)
        return self._real

    def load(self, stream):
        import copy
        if not isinstance(stream, str):
            return self._yaml.load(stream)
        key = (self._key, stream)
        if key not in self._memo:
            value = _load_plain(stream) if self._args == () and \
                self._kwargs == {"typ": "safe"} else None
            if value is None:
                value = self._yaml.load(stream)
            if len(self._memo) >= self._MAX:
                self._memo.clear()
            self._memo[key] = value
        return copy.deepcopy(self._memo[key])

    def dump(self, data, stream=None, **kw):
        """ruamel's ``dump``; for plain data (dicts, lists, str, int, float, bool, None) with
        rosbags' settings (``typ='safe'``, block style) libyaml's emitter instead
        (:func:`_dump_plain`: 2 ms instead of 27 for a drive's metadata.yaml, written twice
        per bag), else its text memoised under the same settings (rosbags' writer dumps every
        topic's QoS list, the same one)."""
        import io
        if stream is None or kw or self.__dict__.get("_other") or not _plain(data):
            return self._yaml.dump(data, stream, **kw)
        if self._args == () and self._kwargs == {"typ": "safe"} and \
                dict(self.__dict__.get("_settings", {})) == {"default_flow_style": "False"}:
            # (a small text memoised: rosbags' writer dumps every topic's QoS list, the same)
            key = ("plain", repr(data)) if type(data) is list and len(data) < 4 else None
            text = self._memo.get(key) if key else None
            if text is None:
                text = _dump_plain(data)
                if key and text is not None:
                    if len(self._memo) >= self._MAX:
                        self._memo.clear()
                    self._memo[key] = text
            if text is not None:
                stream.write(text)
                return None
        key = ("dump", self._key, tuple(sorted(self._settings.items())), repr(data))
        if key not in self._memo:
            buf = io.StringIO()
            self._yaml.dump(data, buf)
            if len(self._memo) >= self._MAX:
                self._memo.clear()
            self._memo[key] = buf.getvalue()
        stream.write(self._memo[key])

    def __getattr__(self, name):        # the rest: ruamel's (then dumps are not memoised:
        self.__dict__["_other"] = True   # a method such as indent() may change the output)
        return getattr(self._yaml, name)

    def __setattr__(self, name, value):  # settings go to ruamel's object (and into the dump key)
        if name.startswith("_"):
            object.__setattr__(self, name, value)
        else:                            # (applied when ruamel's object is made: issue 12,
            if self._real is None:       # rosbags' writer sets one for every connection)
                self.__dict__.setdefault("_pending", {})[name] = value
            else:
                setattr(self._real, name, value)
            self.__dict__.setdefault("_settings", {})[name] = repr(value)

    _settings: dict = {}


#: plain scalars that YAML 1.1 (PyYAML) and 1.2 (ruamel) may read differently: yes/no/on/off/y/n,
#: numbers with underscores, colons or a leading zero, 0o/0b/0x, exponents, dates, ~, <<, =
_DOUBTFUL = None


def _load_plain(text: str):
    """``text`` parsed by libyaml (PyYAML's CSafeLoader: ~2 ms instead of ruamel's ~30 for a
    drive's metadata.yaml) when none of its plain scalars could be read differently by YAML
    1.1 and 1.2 (:data:`_DOUBTFUL`), so that the result is ruamel's; None otherwise (ruamel
    parses), or when libyaml is missing or does not take the text (ruamel says what is wrong)."""
    global _DOUBTFUL
    import re

    import yaml
    loader = getattr(yaml, "CSafeLoader", None)
    if loader is None:
        return None
    if _DOUBTFUL is None:
        _DOUBTFUL = re.compile(
            r"(?i:yes|no|on|off|y|n)"
            r"|[-+]?[0-9._]*_[0-9._]*"                       # 1_000
            r"|[-+]?[0-9][0-9_]*(?::[0-9_]+)+(?:\.[0-9_]*)?"  # 1:20 (sexagesimal)
            r"|[-+]?0[0-9_]+"                                # 0755
            r"|[-+]?0[oObBxX][0-9a-fA-F_]*"
            r"|[-+]?[0-9.][0-9_.]*[eE][-+]?[0-9_]*"          # 1e3, 1.5e3
            r"|[0-9]{4}-[0-9]{1,2}-[0-9]{1,2}.*|~|<<|=")
    parser = loader(text)
    try:
        root = parser.get_single_node()          # parsed once: checked, then constructed
        nodes = [root]
        while nodes:
            node = nodes.pop()
            if node is None:
                continue
            if isinstance(node, yaml.ScalarNode):     # (plain: style None, or "" from libyaml)
                if not node.style and (_DOUBTFUL.fullmatch(node.value) or node.tag not in (
                        "tag:yaml.org,2002:str", "tag:yaml.org,2002:int",
                        "tag:yaml.org,2002:float", "tag:yaml.org,2002:bool",
                        "tag:yaml.org,2002:null")):
                    return None
            elif isinstance(node, yaml.MappingNode):
                nodes.extend(x for kv in node.value for x in kv)
            else:
                nodes.extend(node.value)
        return None if root is None else parser.construct_document(root)
    except Exception:
        return None
    finally:
        parser.dispose()


_PLAIN_DUMPER = None


def _dump_plain(data) -> str | None:
    """``data`` (plain) as YAML block text by PyYAML's libyaml emitter, keys sorted as ruamel's
    safe dumper sorts them, no line folding; the strings that YAML 1.2 (ruamel, rosbags' loader)
    would read as numbers but YAML 1.1 (PyYAML) would not (``0o17``, ``1e3``) quoted, so that
    loading the text with ruamel gives ``data`` back (test/test_bags.py).  None without
    libyaml."""
    global _PLAIN_DUMPER
    import re

    import yaml
    if _PLAIN_DUMPER is None:
        base = getattr(yaml, "CSafeDumper", None)
        if base is None:
            _PLAIN_DUMPER = False
        else:
            class Dumper(base):
                pass
            Dumper.add_implicit_resolver(
                "tag:yaml.org,2002:int",
                re.compile(r"^[-+]?(?:0o[0-7]+|0x[0-9a-fA-F]+|[0-9]+)$"), list("-+0123456789"))
            Dumper.add_implicit_resolver(
                "tag:yaml.org,2002:float",
                re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$"
                           r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$"), list("-+.0123456789"))
            _PLAIN_DUMPER = Dumper
    if not _PLAIN_DUMPER:
        return None
    return yaml.dump(data, Dumper=_PLAIN_DUMPER, default_flow_style=False, sort_keys=True,
                     allow_unicode=True, width=1 << 30)


def _plain(x) -> bool:
    """Only dicts, lists and scalars whose repr says what they are (the dump memo's key)."""
    if isinstance(x, dict):
        return all(type(k) is str and _plain(v) for k, v in x.items())
    if isinstance(x, list):
        return all(_plain(v) for v in x)
    return x is None or type(x) in (str, int, float, bool)


def _memoise_rosbags_yaml() -> None:
    import rosbags.rosbag2.metadata as _meta
    import rosbags.rosbag2.reader as _reader
    import rosbags.rosbag2.writer as _writer
    for mod in (_reader, _meta, _writer):
        if getattr(mod, "YAML", None) is not _MemoYAML:
            mod.YAML = _MemoYAML


_memoise_rosbags_yaml()


def _memoise_mcap_version() -> None:
    """rosbags' MCAP writer looks its own version up (``importlib.metadata``: ~3-5 ms, a
    search of sys.path) for the header of every file it opens; the answer, memoised."""
    import rosbags.rosbag2.storage_mcap as _mcap
    if not getattr(_mcap.version, "cache_info", None):
        _mcap.version = functools.lru_cache(maxsize=None)(_mcap.version)


_memoise_mcap_version()


def _memoise_mcap_index() -> None:
    """rosbags' MCAP reader parses a file's summary section (schemas, channels, chunk indexes,
    statistics: 5-10 ms for a drive) on every open, and one ``roadcalc invert`` opens its input
    some eight times: the parse is memoised by the summary's bytes (read whole: a few tens of
    kB; the parse is a function of them alone), its result copied into each reader (``close``
    clears the reader's own), the connections' owner set to the reader."""
    from rosbags.rosbag2.storage_mcap import McapReader

    if getattr(McapReader.read_index, "_memoised", False):
        return
    parse = McapReader.read_index
    memo: dict = {}

    def read_index(self) -> None:
        if self.schemas or self.channels or self.chunks or self.connections:
            return parse(self)
        self.bio.seek(self.data_end)
        key = self.bio.read()
        if key not in memo:
            parse(self)
            if len(memo) >= 16:
                memo.clear()
            memo[key] = (dict(self.schemas), dict(self.channels), list(self.chunks),
                         self.statistics, list(self.connections))
            return
        schemas, channels, chunks, statistics, connections = memo[key]
        self.schemas.update(schemas)
        self.channels.update(channels)
        self.chunks.extend(chunks)
        self.statistics = statistics
        self.connections.extend(c._replace(owner=self) for c in connections)

    read_index._memoised = True
    McapReader.read_index = read_index


_memoise_mcap_index()


# --------------------------------------------------------------------------------------------
# stamps
# --------------------------------------------------------------------------------------------
def _seconds_to_ns(t: np.ndarray) -> np.ndarray:
    """Float seconds (n,) -> int64 ns (n,), to the nearest ns (split so that large t keep ns)."""
    sec = np.floor(t)
    ns = np.rint((t - sec) * 1e9).astype(np.int64)
    return sec.astype(np.int64) * _NS + ns


def _ns_to_seconds(ns: np.ndarray) -> np.ndarray:
    """int64 ns (n,) -> float seconds (n,): sec + 1e-9 nanosec."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // _NS).astype(np.float64) + (ns % _NS).astype(np.float64) * 1e-9


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
@dataclass
class Drive:
    """A drive read from a bag: per-wheel arrays on one uniform time base.

    Attributes
    ----------
    path : pathlib.Path
        The bag directory.
    t : ndarray, shape (n,)
        Sample times [s] (header stamps).
    wrench : dict[str, ndarray of shape (n, 6)] or None
        Spindle load per wheel ``[Fx, Fy, Fz, Mx, My, Mz]`` [N, N m]; None only when read with
        ``require_wrench=False`` from a bag without wrench topics.
    sample_period : float
        Uniform sample period [s].
    states : dict[str, tuple of 3 ndarrays of shape (n, 6)] or None
        ``(position, velocity, acceleration)`` per wheel when ``/spindle/<w>/state`` is present.
    profiles : dict[str, ndarray of shape (n, 6)] or None
        Virtual road profile u_j per wheel when ``/road/<w>/profile`` is present.
    stamps_ns : ndarray of int64, shape (n,)
        The exact stamps [ns].
    partial : str or None
        Reason recorded by :meth:`BagWriter.mark_partial`, None for a complete bag.
    topics : dict[str, str]
        Every topic of the bag and its message type.
    """

    path: Path
    t: np.ndarray
    wrench: dict[str, np.ndarray] | None
    sample_period: float
    states: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
    profiles: dict[str, np.ndarray] | None = None
    stamps_ns: np.ndarray | None = None
    partial: str | None = None
    topics: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    def wrench_array(self) -> np.ndarray:
        """Spindle loads as one array.

        Returns
        -------
        ndarray, shape (4, n, 6)
            Wheels in :data:`WHEELS` order.
        """
        if self.wrench is None:
            raise BagError(f"{self.path}: the drive holds no /spindle/<wheel>/wrench topics")
        return np.stack([self.wrench[w] for w in WHEELS])


#: appended to read errors of a damaged storage file (roadcalc_ros.io.repair)
_REPAIR_HINT = "; `roadcalc repair {path}` recovers its complete messages"


def _check_bag_dir(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: bag directory does not exist")
    if not path.is_dir():
        raise BagError(f"{path}: not a directory (a rosbag2 bag is a directory with metadata.yaml)")
    if not (path / "metadata.yaml").is_file():
        if any(path.glob("*.mcap")):
            raise BagError(f"{path}: metadata.yaml missing (an unfinished recording?); "
                           f"`roadcalc repair {path}` recovers its messages")
        raise BagError(f"{path}: metadata.yaml missing (not a rosbag2 bag directory)")


def _storage_names(path: Path) -> str:
    names = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3", ".zstd"))
    return ", ".join(names) or "no storage file"


def _open_reader(path: Path, *, shared: bool = True) -> Reader:
    """An open rosbags ``Reader`` of the bag directory ``path`` (BagError naming what is wrong).

    Inside :func:`shared_readers` (and ``shared``) the reader opened first is handed out again
    while the bag's files are unchanged; its ``close`` then waits for the block's end.  A
    caller that keeps a reader across a ``yield`` (a generator) passes ``shared=False``."""
    _check_bag_dir(path)
    cache = getattr(_SHARED, "readers", None) if shared else None
    if cache is not None:
        key = _bag_signature(path)
        r = cache.get(key)
        if r is None:
            r = cache[key] = _open_new(path)
        return _Borrowed(r)
    return _open_new(path)


def _open_new(path: Path) -> Reader:
    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:  # rosbags raises ReaderError, KeyError, struct errors ...
        err = " ".join(str(err).split())     # one line (YAML errors span several)
        raise BagError(f"{path}: cannot open bag (metadata.yaml, {_storage_names(path)}): {err}"
                       f"{_REPAIR_HINT.format(path=path)}") from None
    return reader


#: ``readers``: the open readers of :class:`shared_readers` by bag signature (None outside
#: it), per thread
_SHARED = threading.local()


def _bag_signature(path: Path) -> tuple:
    """The directory and every file's name, size and modification time: a bag rewritten (or
    repaired) meanwhile has another signature, so it is opened anew."""
    files = []
    for p in sorted(path.iterdir()):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((p.name, st.st_size, st.st_mtime_ns))
    return (str(path.resolve()), tuple(files))


class _Borrowed:
    """A shared reader as its user sees it: everything but ``close`` (and ``with``) passed on."""

    __slots__ = ("_reader",)

    def __init__(self, reader):
        self._reader = reader

    def __getattr__(self, name):
        return getattr(self._reader, name)

    def close(self) -> None:
        """(the reader stays open until :func:`shared_readers` ends)"""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class shared_readers:
    """``with shared_readers():`` a bag that the io readers open several times (``roadcalc
    invert`` opens its input eight times: topics, wrenches, sensors, truth, ...) is opened once
    in this thread: rosbags parses metadata.yaml with ruamel at every open, ~25 ms for a drive
    with sensors and truth (issue 12).  The readers are closed when the outermost block ends;
    a bag whose files change meanwhile is opened again."""

    def __enter__(self):
        self._outer = getattr(_SHARED, "readers", None) is None
        if self._outer:
            _SHARED.readers = {}
        return self

    def __exit__(self, *exc):
        if self._outer:
            readers = _SHARED.readers
            _SHARED.readers = None
            for r in readers.values():
                try:
                    r.close()
                except Exception:             # closing only: nothing was written
                    pass
        return False


def _read_raw(reader: Reader, path: Path, topics: Iterable[str]) -> dict[str, list[tuple[int, bytes]]]:
    """Raw messages ``(log time ns, cdr bytes)`` of ``topics`` in storage order, counted against
    metadata.yaml."""
    topics = list(topics)
    conns = [c for c in reader.connections if c.topic in topics]
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    if not conns:  # rosbags reads every connection when given none
        return out
    fast = _read_raw_fast(reader, path, topics, conns) if _FAST_PATH else None
    if fast is not None:
        return fast
    current = None
    try:
        for conn, logtime, raw in reader.messages(connections=conns):
            current = conn.topic
            out[current].append((logtime, raw))
    except Exception as err:
        where = (f"after topic {current} sample {len(out[current]) - 1}" if current
                 else "before the first message")
        err = " ".join(str(err).split())
        raise BagError(f"{path}: corrupt or truncated storage ({_storage_names(path)}) {where}: {err}"
                       f"{_REPAIR_HINT.format(path=path)}") from None
    for topic in topics:
        expected = sum(c.msgcount for c in conns if c.topic == topic)
        if len(out[topic]) != expected:
            raise BagError(
                f"{path}: topic {topic}: metadata.yaml counts {expected} messages but the storage "
                f"yielded {len(out[topic])} (truncated file, or metadata QoS/type differing from "
                "the MCAP channel)" + _REPAIR_HINT.format(path=path)
            )
    return out


def _read_raw_fast(reader: Reader, path: Path, topics: list[str], conns):
    """:func:`_read_raw` through :mod:`roadcalc_ros.io.mcapfast` (numpy over the chunks and
    their message index), or None when it does not apply: rosbags then reads message by
    message (and reports what is damaged)."""
    from roadcalc_ros.io.mcapfast import read_raw

    out = read_raw(reader, topics, conns)
    if out is None:
        return None
    for topic in topics:
        if len(out[topic]) != sum(c.msgcount for c in conns if c.topic == topic):
            return None         # rosbags reads it again and says what is wrong
    return out


def _deserialize(store, raw: bytes, msgtype: str, path: Path, topic: str, index: int):
    try:
        return store.deserialize_cdr(raw, msgtype)
    except Exception as err:
        raise BagError(f"{path}: topic {topic} sample {index}: cannot deserialise {msgtype}: {err}") from None


def _custom_data(reader: Reader) -> dict[str, str]:
    """metadata.yaml ``custom_data`` of an open directory reader ({} when absent)."""
    meta = getattr(getattr(reader, "storage", None), "metadata", None)
    return dict(getattr(meta, "custom", None) or {})


def _topic_types(reader: Reader) -> dict[str, str]:
    return {name: info.msgtype for name, info in reader.topics.items()}


def _check_digest(reader: Reader, path: Path, topic: str) -> None:
    """The bag's type hash (metadata.yaml ``type_description_hash``, RIHS01) equals that of the
    definition in the typestore; bags without hashes (before ROS 2 Iron) are not checked."""
    store = typestore()
    for conn in reader.connections:
        if conn.topic == topic and conn.digest.startswith("RIHS01_"):
            ours = store.hash_rihs01(conn.msgtype)
            if conn.digest != ours:
                raise BagError(
                    f"{path}: topic {topic}: type {conn.msgtype} was written with another definition "
                    f"(hash {conn.digest} in the bag, {ours} here)"
                )


def _register_from_bag(store, reader: Reader, path: Path, topic: str) -> None:
    """Register a type unknown to the typestore from the definition stored in the bag (MCAP
    schema, ros2msg text) – as rosbags' AnyReader does."""
    from rosbags.interfaces import MessageDefinitionFormat

    conn = next(c for c in reader.connections if c.topic == topic)
    if conn.msgdef.format != MessageDefinitionFormat.MSG or not conn.msgdef.data:
        raise BagError(f"{path}: topic {topic}: message type {conn.msgtype} unknown here and not defined in the bag")
    try:
        types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
    except Exception as err:
        raise BagError(f"{path}: topic {topic}: cannot parse the bag's definition of {conn.msgtype}: {err}") from None
    store.register({k: v for k, v in types.items() if k not in store.fielddefs})


def _check_type(path: Path, topic: str, found: str, expected: str) -> None:
    if found != expected:
        raise BagError(f"{path}: topic {topic} has type {found}, expected {expected}")


def _check_finite(path: Path, topic: str, wheel: str, what: str, arr: np.ndarray, names) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise BagError(
            f"{path}: topic {topic}: non-finite {what} {arr[i, j]} at sample {i} "
            f"(wheel {wheel}, channel {names[j]})"
        )


def _decode_wheel_topic(store, path, topic, wheel, msgtype, raws, arrays):
    """Decode one wheel topic into stamps (n,) int64 and the named (n, 6) arrays.

    ``arrays`` lists ``(attribute getter, name)``; custom types are checked for ``wheel``."""
    n = len(raws)
    has_wheel = msgtype != WRENCH_TYPE
    if _FAST_PATH and n:
        fast = _decode_fixed(store, raws, msgtype, 6 * len(arrays))
        if fast is not None:
            stamps, floats, first = fast
            if has_wheel and first.wheel and first.wheel != wheel:
                raise BagError(f"{path}: topic {topic} sample 0: field wheel is {first.wheel!r}, expected {wheel!r}")
            return stamps, [np.ascontiguousarray(floats[:, 6 * j:6 * j + 6]) for j in range(len(arrays))]
    stamps = np.empty(n, dtype=np.int64)
    values = [np.empty((n, 6)) for _ in arrays]
    for i, (_, raw) in enumerate(raws):
        msg = _deserialize(store, raw, msgtype, path, topic, i)
        stamp = msg.header.stamp
        stamps[i] = stamp.sec * _NS + stamp.nanosec
        if has_wheel and msg.wheel and msg.wheel != wheel:
            raise BagError(f"{path}: topic {topic} sample {i}: field wheel is {msg.wheel!r}, expected {wheel!r}")
        for (getter, _), out in zip(arrays, values):
            out[i] = getter(msg)
    return stamps, values


def _decode_fixed(store, raws, msgtype: str, k: int):
    """Vectorised decode of messages of one fixed CDR layout (the inverse of
    ``BagWriter._write_fixed``): all of the same length, the bytes between the stamp and the
    trailing ``k`` float64 identical (constant frame_id and strings). Verified against the
    typestore on the first and the last message.

    Returns ``(stamps_ns (n,), floats (n, k), first message)`` or None when the layout differs
    (the caller then deserialises message by message).
    """
    rows = getattr(raws, "rows", None)     # io.mcapfast.RawMessages: the bytes as an array
    size = rows.shape[1] if rows is not None else len(raws[0][1])
    start = size - 8 * k
    if start < 12 or sys.byteorder != "little":
        return None
    if rows is not None:
        buf = rows
    else:
        if any(len(raw) != size for _, raw in raws):
            return None
        buf = np.frombuffer(b"".join(raw for _, raw in raws), dtype=np.uint8).reshape(len(raws), size)
    if buf[0, 1] != 1 or not (buf[:, 12:start] == buf[0, 12:start]).all() or not (buf[:, :4] == buf[0, :4]).all():
        return None
    stamps = (buf[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64) * _NS
              + buf[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64))
    floats = buf[:, start:].copy().view("<f8").astype(np.float64)
    try:
        checks = [(0, store.deserialize_cdr(raws[0][1], msgtype)), (-1, store.deserialize_cdr(raws[-1][1], msgtype))]
    except Exception:
        return None
    for i, msg in checks:
        ref = np.concatenate([np.ravel(x) for x in _float_fields(msg, msgtype)])
        if stamps[i] != msg.header.stamp.sec * _NS + msg.header.stamp.nanosec or not np.array_equal(
                ref, floats[i], equal_nan=True):
            return None
    return stamps, floats, checks[0][1]


def _float_fields(msg, msgtype: str) -> list:
    if msgtype == WRENCH_TYPE:
        return [_wrench_vec(msg)]
    if msgtype == STATE_TYPE:
        return [msg.position, msg.velocity, msg.acceleration]
    if msgtype in _XYZ_TYPES:
        v = getattr(msg, _XYZ_TYPES[msgtype])
        return [(v.x, v.y, v.z)]
    if msgtype in _SENSOR_FIELDS:
        return [np.ravel(_getter(key)(msg)) for key, _ in _SENSOR_FIELDS[msgtype]]
    return [msg.displacement]


#: stamped types of three float64 (x, y, z) after the header: type -> member holding them
_XYZ_TYPES = {"geometry_msgs/msg/PointStamped": "point", "geometry_msgs/msg/Vector3Stamped": "vector"}
#: fixed-layout sensor types of a real drive (DESIGN.md "Recorded sensors"): every float64 after
#: the header and the constant strings, in CDR order (the fast paths apply to them too)
_SENSOR_FIELDS = {
    "sensor_msgs/msg/Imu": [("orientation.x", 1), ("orientation.y", 1), ("orientation.z", 1),
                            ("orientation.w", 1), ("orientation_covariance", 9),
                            *[(f"angular_velocity.{c}", 1) for c in "xyz"],
                            ("angular_velocity_covariance", 9),
                            *[(f"linear_acceleration.{c}", 1) for c in "xyz"],
                            ("linear_acceleration_covariance", 9)],
    "nav_msgs/msg/Odometry": [*[(f"pose.pose.position.{c}", 1) for c in "xyz"],
                              *[(f"pose.pose.orientation.{c}", 1) for c in "xyzw"],
                              ("pose.covariance", 36),
                              *[(f"twist.twist.linear.{c}", 1) for c in "xyz"],
                              *[(f"twist.twist.angular.{c}", 1) for c in "xyz"],
                              ("twist.covariance", 36)],
}
#: read_topic_arrays fast path: type -> [(field key, number of float64)], in CDR order
_FIXED_FIELDS = {
    **_SENSOR_FIELDS,
    STATE_TYPE: [("position", 6), ("velocity", 6), ("acceleration", 6)],
    PROFILE_TYPE: [("displacement", 6)],
    WRENCH_TYPE: [(f"wrench.{g}.{c}", 1) for g in ("force", "torque") for c in "xyz"],
    **{t: [(f"{m}.{c}", 1) for c in "xyz"] for t, m in _XYZ_TYPES.items()},
}


def _fast_topic_arrays(store, raws, msgtype):
    """Vectorised read_topic_arrays for the per-sample types of this package (None: fall back)."""
    spec = _FIXED_FIELDS.get(msgtype)
    if not _FAST_PATH or spec is None or not raws:
        return None
    fast = _decode_fixed(store, raws, msgtype, sum(k for _, k in spec))
    if fast is None:
        return None
    stamps, floats, first = fast
    n = len(raws)
    fields: dict[str, Any] = {"header.frame_id": np.full(n, first.header.frame_id)}
    if hasattr(first, "wheel"):
        fields["wheel"] = np.full(n, first.wheel)
    if hasattr(first, "child_frame_id"):
        fields["child_frame_id"] = np.full(n, first.child_frame_id)
    col = 0
    for key, k in spec:
        fields[key] = np.ascontiguousarray(floats[:, col] if k == 1 else floats[:, col:col + k])
        col += k
    return stamps, fields


def _wrench_vec(msg) -> tuple:
    f, m = msg.wrench.force, msg.wrench.torque
    return (f.x, f.y, f.z, m.x, m.y, m.z)


_GROUPS = {
    # name: (topic function, type, [(getter, what)], channel names)
    "wrench": (wrench_topic, WRENCH_TYPE, [(_wrench_vec, "wrench")], WRENCH_CHANNELS),
    "states": (
        state_topic,
        STATE_TYPE,
        [
            (lambda m: m.position, "position"),
            (lambda m: m.velocity, "velocity"),
            (lambda m: m.acceleration, "acceleration"),
        ],
        VECTOR_CHANNELS,
    ),
    "profiles": (profile_topic, PROFILE_TYPE, [(lambda m: m.displacement, "displacement")], VECTOR_CHANNELS),
}


def _check_stamps(path: Path, topic: str, stamps: np.ndarray) -> int:
    """Strictly increasing, uniform stamps; returns the period in ns (float)."""
    n = stamps.shape[0]
    if n < 2:
        raise BagError(f"{path}: topic {topic}: {n} sample(s); a drive needs at least 2 to define its sample period")
    dt = np.diff(stamps)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0)) + 1
        raise BagError(
            f"{path}: topic {topic}: stamps not increasing at sample {i} "
            f"({_ns_to_seconds(stamps[i - 1:i])[0]:.9f} s -> {_ns_to_seconds(stamps[i:i + 1])[0]:.9f} s)"
        )
    # uniform: every step within rtol T + 1 ns of the median step T (each stamp is rounded to the
    # nearest ns, so a step of an exact period T may be off by up to 1 ns)
    median = float(np.median(dt))
    dev = np.abs(dt - median)
    tol = UNIFORM_RTOL * median + 1.0
    if (dev > tol).any():
        i = int(np.argmax(dev > tol)) + 1
        raise BagError(
            f"{path}: topic {topic}: non-uniform stamps at sample {i}: step {dt[i - 1] * 1e-9:.9g} s, "
            f"median step {median * 1e-9:.9g} s (tolerance {tol * 1e-9:.3g} s)"
        )
    # the period: mean step over the whole drive [ns]
    return float((stamps[-1] - stamps[0]) / (n - 1))


def read_drive(path, *, require_wrench: bool = True) -> Drive:
    """Read a drive (a rosbag2 directory) into per-wheel arrays.

    Reads ``/spindle/<w>/wrench`` for the four wheels and, when present, ``/spindle/<w>/state``
    and ``/road/<w>/profile``. Each group must be present for all four wheels or none.

    Parameters
    ----------
    path : str or os.PathLike
        The bag directory (``metadata.yaml`` + ``*.mcap``).
    require_wrench : bool
        When False a bag without wrench topics is accepted (e.g. an inversion output with only
        profiles); ``Drive.wrench`` is then None.

    Returns
    -------
    Drive

    Raises
    ------
    BagError
        Missing directory or metadata.yaml, unreadable/corrupt MCAP, a wheel topic missing, a
        wrong message type, a message count differing from metadata.yaml, an empty topic,
        NaN/Inf values (wheel, sample, channel), non-increasing or non-uniform stamps, wheels or
        topic groups whose stamps differ.
    """
    path = Path(path)
    reader = _open_reader(path)
    try:
        types = _topic_types(reader)
        partial = _custom_data(reader).get(PARTIAL_KEY)
        wanted: dict[str, list[str]] = {}
        for name, (topic_of, msgtype, _, _) in _GROUPS.items():
            present = [w for w in WHEELS if topic_of(w) in types]
            if not present and not (name == "wrench" and require_wrench):
                continue
            missing = [w for w in WHEELS if w not in present]
            if missing:
                raise BagError(
                    f"{path}: topic {topic_of(missing[0])} missing (wheels present: "
                    f"{', '.join(present) or 'none'}; topics in bag: {', '.join(sorted(types)) or 'none'})"
                )
            for w in WHEELS:
                _check_type(path, topic_of(w), types[topic_of(w)], msgtype)
                _check_digest(reader, path, topic_of(w))
            wanted[name] = [topic_of(w) for w in WHEELS]
        if not wanted:
            raise BagError(f"{path}: no drive topics (/spindle/<w>/wrench, /spindle/<w>/state, /road/<w>/profile)")
        raws = _read_raw(reader, path, [t for ts in wanted.values() for t in ts])
    finally:
        reader.close()

    store = typestore()
    result: dict[str, Any] = {}
    ref_stamps = None
    ref_topic = ""
    period = float("nan")
    for name, topics in wanted.items():
        _, msgtype, getters, channels = _GROUPS[name]
        per_wheel = {}
        for w, topic in zip(WHEELS, topics):
            if not raws[topic]:
                raise BagError(f"{path}: topic {topic} is empty (0 messages)")
            stamps, values = _decode_wheel_topic(store, path, topic, w, msgtype, raws[topic], getters)
            for (_, what), arr in zip(getters, values):
                _check_finite(path, topic, w, what, arr, channels)
            if ref_stamps is None:
                period = _check_stamps(path, topic, stamps)
                ref_stamps, ref_topic = stamps, topic
            else:
                _compare_stamps(path, ref_topic, ref_stamps, topic, stamps, period)
            per_wheel[w] = values[0] if len(values) == 1 else tuple(values)
        result[name] = per_wheel
    return Drive(
        path=path,
        t=_ns_to_seconds(ref_stamps),
        wrench=result.get("wrench"),
        sample_period=period * 1e-9,
        states=result.get("states"),
        profiles=result.get("profiles"),
        stamps_ns=ref_stamps,
        partial=partial,
        topics=types,
    )


def _compare_stamps(path, ref_topic, ref, topic, stamps, period) -> None:
    if stamps.shape != ref.shape:
        raise BagError(
            f"{path}: topic {topic} has {stamps.shape[0]} samples, topic {ref_topic} has {ref.shape[0]}: "
            "the wheels must share stamps"
        )
    tol = UNIFORM_RTOL * period + 1.0
    diff = np.abs(stamps - ref) > tol
    if diff.any():
        i = int(np.argmax(diff))
        raise BagError(
            f"{path}: topic {topic} sample {i}: stamp {stamps[i] * 1e-9:.9f} s differs from "
            f"{ref_topic} ({ref[i] * 1e-9:.9f} s): the wheels must share stamps"
        )


# -- generic topics ---------------------------------------------------------------------------
def _leaves(store, msgtype: str, prefix: str = "") -> list[tuple[str, tuple]]:
    """Dotted paths of the leaf fields of ``msgtype`` with their field descriptors."""
    out = []
    for name, desc in store.fielddefs[msgtype][1]:
        path = prefix + name
        if desc[0] == Nodetype.NAME:
            out += _leaves(store, desc[1], path + ".")
        else:
            out.append((path, desc))
    return out


def _has_header(store, msgtype: str) -> bool:
    return any(name == "header" and desc == (Nodetype.NAME, "std_msgs/msg/Header")
               for name, desc in store.fielddefs[msgtype][1])


def _getter(path: str) -> Callable:
    parts = path.split(".")

    def get(msg):
        for p in parts:
            msg = getattr(msg, p)
        return msg

    return get


def read_topic_arrays(path, topic: str, *, msgtype: str | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read any topic into arrays, one row per message (e.g. the ``/truth/...`` topics).

    Parameters
    ----------
    path : str or os.PathLike
        The bag directory.
    topic : str
        Topic name.
    msgtype : str, optional
        When given, the topic's type must be this.

    Returns
    -------
    t : ndarray, shape (n,)
        ``header.stamp`` [s] when the type has a ``std_msgs/Header header``, else the log time.
    fields : dict[str, ndarray]
        One entry per leaf field, keyed by its dotted path (``"wrench.force.x"``,
        ``"header.frame_id"``, ``"displacement"``): shape (n,) for scalars and strings, (n, k) for
        fixed arrays and equal-length sequences (a list of arrays when lengths differ).
        ``header.stamp`` is not repeated here (it is ``t``).

    Raises
    ------
    BagError
        Missing bag or topic, wrong type, unknown type, corrupt storage, message count differing
        from metadata.yaml. The values are not checked (NaN are returned as they are).
    """
    return read_topics_arrays(path, [topic], msgtypes=None if msgtype is None else {topic: msgtype})[topic]


def read_topics_arrays(path, topics, *, msgtypes: Mapping[str, str] | None = None
                       ) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """:func:`read_topic_arrays` for several topics in one pass over the bag.

    Returns ``{topic: (t, fields)}``; ``msgtypes`` optionally maps topics to their required type.
    """
    path = Path(path)
    topics = list(dict.fromkeys(topics))
    msgtypes = dict(msgtypes or {})
    reader = _open_reader(path)
    try:
        types = _topic_types(reader)
        store = typestore()
        for topic in topics:
            if topic not in types:
                raise BagError(f"{path}: topic {topic} missing (topics in bag: {', '.join(sorted(types)) or 'none'})")
            if topic in msgtypes:
                _check_type(path, topic, types[topic], msgtypes[topic])
            if types[topic] not in store.fielddefs:
                _register_from_bag(store, reader, path, topic)
            _check_digest(reader, path, topic)
        raws_by_topic = _read_raw(reader, path, topics)
    finally:
        reader.close()
    return {topic: _decode_topic(store, path, topic, types[topic], raws_by_topic[topic])
            for topic in topics}


def _set_leaf(msg, path: str, value) -> None:
    parts = path.split(".")
    for p in parts[:-1]:
        msg = getattr(msg, p)
    setattr(msg, parts[-1], value)


def _float_slots(store, msgtype: str, msg0, leaves, header: bool):
    """The CDR bytes of ``msg0`` (uint8 array), the byte offsets of every float64 it holds per
    leaf (scalars, arrays, sequences: found by serialising a probe with that value changed, as
    io.msgbatch does) and the mask of the bytes that vary (those floats, and the stamp when the
    type has a header), or None when the layout does not allow it."""
    import copy

    from roadcalc_ros.io.mcapwrite import _probe_values

    ser = store.serialize_cdr
    template = np.frombuffer(bytes(ser(msg0, msgtype)), dtype=np.uint8)
    size = template.shape[0]
    if size < 12 or template[1] != 1:              # CDR little-endian
        return None
    variable = np.zeros(size, dtype=bool)
    if header:
        variable[4:12] = True
    slots = {}                                     # leaf -> byte offsets of its float64
    for key, desc in leaves:
        node, detail = desc
        value = _getter(key)(msg0)
        if node == Nodetype.BASE and detail[0] == "float64":
            probes = [(None, float(value))]
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE) and detail[0][0] == Nodetype.BASE \
                and detail[0][1][0] == "float64":
            probes = list(enumerate(np.asarray(value, dtype=np.float64).tolist()))
        else:
            continue
        offs = []
        for j, v in probes:
            probe = copy.deepcopy(msg0)
            pv = _probe_values(v)
            if j is None:
                _set_leaf(probe, key, pv)
            else:
                arr = np.array(value, dtype=np.float64)
                arr[j] = pv
                _set_leaf(probe, key, arr)
            other = np.frombuffer(bytes(ser(probe, msgtype)), dtype=np.uint8)
            if other.shape != template.shape:
                return None
            diff = np.flatnonzero(other != template)
            pos = bytes(other).find(np.float64(pv).tobytes(), max(0, int(diff[0]) - 7)) \
                if diff.size else -1
            if pos < 0 or not (pos <= diff[0] and diff[-1] < pos + 8) or variable[pos:pos + 8].any():
                return None
            variable[pos:pos + 8] = True
            offs.append(pos)
        slots[key] = offs
    return template, slots, variable


def _probed_topic_arrays(store, raws, msgtype, leaves, header):
    """The message-by-message result of :func:`_decode_topic` with numpy, for a topic whose
    messages share one CDR layout that is not in :data:`_FIXED_FIELDS` (e.g. JointState with
    constant names): message 0 is deserialised, its float64 located in its bytes
    (:func:`_float_slots`), every other byte (strings, lengths, integers) must be equal in all
    messages, and the last message is checked against the typestore.  None when any of this
    does not hold (the caller deserialises every message)."""
    n = len(raws)
    if n == 0 or sys.byteorder != "little":
        return None
    rows = getattr(raws, "rows", None)
    if rows is None:
        size = len(raws[0][1])
        if any(len(raw) != size for _, raw in raws):
            return None
        rows = np.frombuffer(b"".join(raw for _, raw in raws), dtype=np.uint8).reshape(n, size)
    try:
        msg0 = store.deserialize_cdr(rows[0].tobytes(), msgtype)
        last = store.deserialize_cdr(rows[-1].tobytes(), msgtype)
        found = _float_slots(store, msgtype, msg0, leaves, header)
        if found is None:
            return None
        template, slots, variable = found
        if template.shape[0] != rows.shape[1] or not (template == rows[0]).all():
            return None
        if not (rows[:, ~variable] == template[~variable]).all():
            return None
        if header:
            stamps = (rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64) * _NS
                      + rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64))
            for i, msg in ((0, msg0), (-1, last)):
                if stamps[i] != msg.header.stamp.sec * _NS + msg.header.stamp.nanosec:
                    return None
        else:
            stamps = np.asarray(raws.ns if hasattr(raws, "ns") else [k for k, _ in raws], dtype=np.int64)
        fields: dict[str, Any] = {}
        for key, desc in leaves:
            if key in slots:
                offs = slots[key]
                vals = np.empty((n, len(offs)), dtype=np.float64)
                for j, pos in enumerate(offs):
                    vals[:, j] = rows[:, pos:pos + 8].copy().view("<f8")[:, 0]
                arr = vals[:, 0] if desc[0] == Nodetype.BASE else vals
                ref = np.asarray(_getter(key)(last), dtype=np.float64)
                if not np.array_equal(arr[-1], ref, equal_nan=True):
                    return None
                fields[key] = np.ascontiguousarray(arr)
            else:
                v0, vl = _getter(key)(msg0), _getter(key)(last)
                if not np.array_equal(np.asarray(v0), np.asarray(vl)):
                    return None
                fields[key] = np.asarray([v0] * n)
        return stamps, fields
    except Exception:
        return None


def _decode_topic(store, path, topic, found, raws):
    """(t, fields) of one topic's raw messages (fast path for the per-sample types)."""
    fast = _fast_topic_arrays(store, raws, found)
    if fast is not None:
        return _ns_to_seconds(fast[0]), fast[1]
    header = _has_header(store, found)
    leaves = [(p, d) for p, d in _leaves(store, found) if not (header and p.startswith("header.stamp."))]
    probed = _probed_topic_arrays(store, raws, found, leaves, header) if _FAST_PATH else None
    if probed is not None:
        return _ns_to_seconds(probed[0]), probed[1]
    getters = [_getter(p) for p, _ in leaves]
    columns: list[list] = [[] for _ in leaves]
    stamps = np.empty(len(raws), dtype=np.int64)
    for i, (logtime, raw) in enumerate(raws):
        msg = _deserialize(store, raw, found, path, topic, i)
        if header:
            stamps[i] = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
        else:
            stamps[i] = logtime
        for col, get in zip(columns, getters):
            col.append(get(msg))
    fields: dict[str, np.ndarray] = {}
    for (p, desc), col in zip(leaves, columns):
        if desc[0] == Nodetype.BASE:
            fields[p] = np.asarray(col)
        elif len({len(c) for c in col}) <= 1:
            fields[p] = np.asarray(col) if col else np.empty((0, 0))
        else:
            fields[p] = [np.asarray(c) for c in col]
    return _ns_to_seconds(stamps), fields


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
_NUMPY_TYPES = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8,
    "int8": np.int8, "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16,
    "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
    "float32": np.float32, "float64": np.float64,
}


class _CrcMcapWriter(McapWriter):
    """rosbags' MCAP storage writer, plus the CRC-32 of each chunk's records (MCAP spec, Chunk
    record: ``uncompressed_crc``; rosbags writes 0 = "not computed"). Readers (rosbags, mcap)
    then detect a corrupted chunk instead of returning altered values."""

    # Chunk record: opcode (1 byte), record length (uint64), message_start_time,
    # message_end_time, uncompressed_size (3 x uint64), then uncompressed_crc (uint32)
    _CRC_OFFSET = 1 + 8 + 3 * 8

    def close_chunk(self) -> None:
        crc = zlib.crc32(self.chunk.bio.getbuffer())
        start = self.bio.tell()
        super().close_chunk()
        # patch the CRC in place with pwrite (the file position is untouched, so an interrupt
        # here leaves at worst CRC 0, which readers take as "not computed")
        self.bio.flush()
        os.pwrite(self.bio.fileno(), struct.pack("<I", crc), start + self._CRC_OFFSET)


class _Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CrcMcapWriter}


def add_bag_file(bag, part, name: str | None = None) -> Path:
    """Add the storage file of the single-file bag ``part`` to the bag ``bag`` as one more file
    of a multi-file bag (rosbag2: metadata.yaml ``relative_file_paths`` and ``files``), without
    touching ``bag``'s existing storage files; ``part`` is consumed (its file is moved).

    ``part`` must hold only topics that ``bag`` does not have.  When ``bag`` already lists a
    file of the same ``name`` (default: the part's file name), that file and its topics are
    replaced.  metadata.yaml is rewritten atomically.  Returns the added file's path.
    """
    import yaml

    bag, part = Path(bag), Path(part)
    _check_bag_dir(bag)
    _check_bag_dir(part)

    def load(p):
        try:
            return yaml.safe_load((p / "metadata.yaml").read_text(encoding="utf8"))
        except Exception as err:
            raise BagError(f"{p}: metadata.yaml unreadable: {err}") from None

    meta, pmeta = load(bag), load(part)
    info, pinfo = meta["rosbag2_bagfile_information"], pmeta["rosbag2_bagfile_information"]
    if len(pinfo["relative_file_paths"]) != 1:
        raise BagError(f"{part}: must be a single-file bag")
    src = part / Path(pinfo["relative_file_paths"][0]).name
    name = name or src.name
    if Path(name).name != name or not name.endswith(".mcap"):
        raise BagError(f"{bag}: file name {name!r} must be a plain *.mcap name")
    if info.get("storage_identifier") != pinfo.get("storage_identifier"):
        raise BagError(f"{part}: storage {pinfo.get('storage_identifier')} differs from {bag}'s")
    # drop an earlier version of the same file (and its topics)
    custom = dict(info.get("custom_data") or {})
    key = f"roadcalc_ros.file_topics.{name}"        # which topics a file added by this function holds
    old = next((f for f in info.get("files", []) if Path(f["path"]).name == name), None)
    if old is not None:
        gone = set(filter(None, str(custom.get(key, "")).split(",")))
        info["files"] = [f for f in info["files"] if f is not old]
        info["relative_file_paths"] = [p for p in info["relative_file_paths"] if Path(p).name != name]
        info["topics_with_message_count"] = [x for x in info["topics_with_message_count"]
                                             if x["topic_metadata"]["name"] not in gone]
    have = {x["topic_metadata"]["name"] for x in info["topics_with_message_count"]}
    ptopics = [x for x in pinfo["topics_with_message_count"]]
    clash = sorted(x["topic_metadata"]["name"] for x in ptopics if x["topic_metadata"]["name"] in have)
    if clash:
        raise BagError(f"{bag}: topic {clash[0]} is in the bag already; a file of a multi-file bag "
                       f"adds new topics only")
    pfile = dict(pinfo["files"][0])
    pfile["path"] = name
    custom[key] = ",".join(x["topic_metadata"]["name"] for x in ptopics)
    info["custom_data"] = custom
    info["relative_file_paths"] = list(info["relative_file_paths"]) + [name]
    info["files"] = list(info.get("files", [])) + [pfile]
    info["topics_with_message_count"] = list(info["topics_with_message_count"]) + ptopics
    info["message_count"] = int(sum(int(f["message_count"]) for f in info["files"]))
    starts = [int(f["starting_time"]["nanoseconds_since_epoch"]) for f in info["files"]]
    ends = [s0 + int(f["duration"]["nanoseconds"]) for s0, f in zip(starts, info["files"])]
    info["starting_time"] = {"nanoseconds_since_epoch": min(starts)}
    info["duration"] = {"nanoseconds": max(ends) - min(starts)}
    dst = bag / name
    tmp_meta = bag / ".metadata.yaml.tmp"
    tmp_meta.write_text(yaml.safe_dump(meta, sort_keys=False, width=100), encoding="utf8")
    shutil.move(str(src), str(dst))
    os.replace(tmp_meta, bag / "metadata.yaml")
    shutil.rmtree(part, ignore_errors=True)
    return dst


def _is_bag_dir(path: Path) -> bool:
    """True for an empty directory or one holding only bag files (safe to delete on overwrite)."""
    allowed = {".yaml", ".mcap", ".db3", ".zstd", ".tmp"}
    return all(p.is_file() and (p.suffix in allowed or p.name == "metadata.yaml") for p in path.iterdir())


class BagWriter:
    """Write per-sample bags (rosbag2 version 9, MCAP, CDR) of the DESIGN.md layout.

    A context manager; on exit (normal or by an exception) the bag is finalised and valid. An
    exception leaving the ``with`` block marks the bag partial (see :meth:`mark_partial`) and is
    re-raised. Without ``with``, call :meth:`close`.

    Parameters
    ----------
    path : str or os.PathLike
        Bag directory to create.
    overwrite : bool
        Replace an existing bag directory (only one that holds nothing but bag files:
        metadata.yaml, ``*.mcap``, ``*.db3``); otherwise an existing path is refused.
    validate : bool
        Check values finite and stamps strictly increasing per topic (default). False writes
        whatever it is given (used to build bad bags in tests); shapes are always checked.
    compress : {None, "zstd"}
        ``"zstd"``: zstd-compressed MCAP chunks (read by rosbags, mcap and rosbag2 alike).

    Notes
    -----
    Every ``write_*`` may be called repeatedly; stamps must keep increasing per topic. The
    ``append_*`` methods take one wheel's samples at a time (a recorder writing windows as they
    arrive) and write to the same topics.
    """

    def __init__(self, path, *, overwrite: bool = False, validate: bool = True,
                 compress: str | None = None):
        self.path = Path(path)
        self.validate = validate
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise BagError(f"{self.path}: exists already (pass overwrite=True to replace a bag)")
            if not self.path.is_dir() or not _is_bag_dir(self.path):
                raise BagError(f"{self.path}: exists and is not a bag directory; refusing to overwrite it")
            shutil.rmtree(self.path)
        self._store = typestore()
        self._writer = _Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress not in (None, "", "none", "zstd"):
            raise BagError(f"{self.path}: compress must be None or 'zstd', got {compress!r}")
        if compress == "zstd":   # zstd-compressed MCAP chunks (metadata.yaml: no file compression)
            from rosbags.rosbag2 import CompressionFormat, CompressionMode
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except OSError:
            raise
        except Exception as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from None
        self._conns: dict[str, Any] = {}
        self._templates: dict[int, np.ndarray] = {}   # verified CDR template per connection
        self._types: dict[str, str] = {}
        self._last: dict[str, int] = {}
        self._partial: list[str] = []
        self._closed = False
        T = self._store.types
        self._Time = T["builtin_interfaces/msg/Time"]
        self._Header = T["std_msgs/msg/Header"]

    # -- context manager ----------------------------------------------------------------------
    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            self.mark_partial(f"writer left by {exc_type.__name__}: {exc}")
        self.close()
        return False

    def __del__(self):  # a forgotten close still leaves a valid bag
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def mark_partial(self, reason: str) -> None:
        """Mark the output partial: ``custom_data["roadcalc_ros.partial"] = reason`` in metadata.yaml.

        Repeated calls join the reasons with ``"; "``. Read back as :attr:`Drive.partial`.
        """
        self._partial.append(str(reason))

    def close(self) -> None:
        """Finalise the bag (MCAP summary and metadata.yaml). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._partial:
            self._writer.set_custom_data(PARTIAL_KEY, "; ".join(self._partial))
        try:
            self._writer.close()
        except OSError:          # disk full, read-only file system: a failed run (exit 1)
            raise
        except Exception as err:
            raise BagError(f"{self.path}: cannot finalise bag: {err}") from None

    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return {topic: self._writer.counts[c.id] for topic, c in self._conns.items()}

    # -- helpers ------------------------------------------------------------------------------
    def _conn(self, topic: str, msgtype: str):
        if self._closed:
            raise BagError(f"{self.path}: writer is closed (topic {topic})")
        conn = self._conns.get(topic)
        if conn is None:
            if msgtype not in self._store.fielddefs:
                raise BagError(f"{self.path}: topic {topic}: message type {msgtype!r} unknown to the typestore")
            msgdef, rihs01 = connection_defs(self._store, msgtype)
            conn = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01)
            self._conns[topic] = conn
            self._types[topic] = msgtype
        elif self._types[topic] != msgtype:
            raise BagError(f"{self.path}: topic {topic} already written as {self._types[topic]}, not {msgtype}")
        return conn

    def _stamps(self, topic: str, t) -> np.ndarray:
        """Check t (n,) and convert to int64 ns; strictly increasing also across calls.

        ``t`` is float seconds, or an integer array of exact nanoseconds.
        """
        if isinstance(t, np.ndarray) and t.dtype.kind in "iu":
            ns = t.astype(np.int64)
            t = ns * 1e-9
        else:
            ns = None
            t = np.asarray(t, dtype=np.float64)
        if t.ndim != 1:
            raise BagError(f"{self.path}: topic {topic}: t must have shape (n,), got {t.shape}")
        bad = ~np.isfinite(t) | (t < 0) | (t >= 2.0**31)
        if bad.any():
            i = int(np.argmax(bad))
            raise BagError(f"{self.path}: topic {topic}: t[{i}] = {float(t[i])} not a time in [0, 2**31) s")
        if ns is None:
            ns = _seconds_to_ns(t)
        if self.validate and ns.size:
            last = self._last.get(topic)
            prev = np.concatenate(([last if last is not None else -1], ns[:-1]))
            bad = ns <= prev
            if bad.any():
                i = int(np.argmax(bad))
                raise BagError(
                    f"{self.path}: topic {topic}: t[{i}] = {float(t[i])!r} s not after the previous sample "
                    f"({float(prev[i]) * 1e-9!r} s); stamps must increase"
                )
        return ns

    def _commit(self, topic: str, ns: np.ndarray) -> None:
        """Remember the last stamp written on ``topic`` (after all checks passed)."""
        if ns.size:
            self._last[topic] = int(ns[-1])

    def _vec6(self, topic: str, wheel: str, what: str, arr, n: int, names) -> np.ndarray:
        arr = np.ascontiguousarray(arr, dtype=np.float64)
        if arr.shape != (n, 6):
            raise BagError(f"{self.path}: topic {topic}: {what} of wheel {wheel} must have shape ({n}, 6), got {arr.shape}")
        if self.validate:
            bad = ~np.isfinite(arr)
            if bad.any():
                i, j = np.argwhere(bad)[0]
                raise BagError(
                    f"{self.path}: topic {topic}: non-finite {what} {arr[i, j]} at sample {i} "
                    f"(wheel {wheel}, channel {names[j]})"
                )
        return arr

    def _wheel(self, wheel: str) -> str:
        if wheel not in WHEELS:
            raise BagError(f"{self.path}: wheel {wheel!r} not one of {WHEELS}")
        return wheel

    def _per_wheel(self, what: str, value) -> dict[str, np.ndarray]:
        """dict[wheel, (n, 6)] or (4, n, 6) -> dict in WHEELS order."""
        if isinstance(value, Mapping):
            missing = [w for w in WHEELS if w not in value]
            extra = [k for k in value if k not in WHEELS]
            if missing or extra:
                raise BagError(
                    f"{self.path}: {what}: wheels must be exactly {WHEELS} "
                    f"(missing {missing}, unknown {extra})"
                )
            return {w: value[w] for w in WHEELS}
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[0] != 4:
            raise BagError(f"{self.path}: {what} must be a dict of wheels or shape (4, n, 6), got {arr.shape}")
        return dict(zip(WHEELS, arr))

    def _header(self, ns: int, frame_id: str):
        return self._Header(stamp=self._Time(sec=ns // _NS, nanosec=ns % _NS), frame_id=frame_id)

    def _write_fixed(self, conn, msgtype: str, ns: np.ndarray, floats: np.ndarray, build,
                     cache: bool = False) -> None:
        """Write ``n`` messages whose CDR layout is fixed: a ``std_msgs/Header`` first (constant
        frame_id), constant strings, then the float64 values ``floats`` (n, k) last.

        The typestore serialises message 0 (``build(0)``); the other messages are that template
        with the stamp (bytes 4-11 after the 4-byte encapsulation header: int32 sec, uint32
        nanosec) and the trailing 8 k bytes of float64 replaced. The result is verified against
        the typestore for the last message; on any mismatch every message is serialised by the
        typestore instead.
        """
        n = ns.shape[0]
        if n == 0:
            return
        ser, write = self._store.serialize_cdr, self._writer.write
        known = self._templates.get(conn.id) if cache and _FAST_PATH else None
        template = known if known is not None else \
            np.frombuffer(bytes(ser(build(0), msgtype)), dtype=np.uint8)
        size, k = template.shape[0], floats.shape[1]
        start = size - 8 * k
        records = None
        little = template[1] == 1  # CDR_LE encapsulation (0x00 0x01)
        if _FAST_PATH and little and start >= 12 and sys.byteorder == "little":
            # the MCAP records of the messages built at once (issue 12: no row copies between)
            from roadcalc_ros.io.mcapwrite import _RECORD_HEAD, fixed_records
            buf = fixed_records(conn.id, ns, template, start, floats)
            rows = buf[:, _RECORD_HEAD:]
            if known is not None:
                # a topic of the append_* methods: its constant part (frame_id, wheel) depends
                # on the topic alone, verified on the topic's first batch
                records = buf
            elif rows[-1].tobytes() == bytes(ser(build(n - 1), msgtype)) and rows[0].tobytes() == template.tobytes():
                records = buf
                if cache:
                    self._templates[conn.id] = template
        if records is None:  # layout not as assumed: the typestore for every message
            for i, stamp in enumerate(ns.tolist()):
                write(conn, stamp, ser(build(i), msgtype))
            return
        # MCAP records built with numpy straight into rosbags' chunk: the same bytes as
        # rosbags' write per message (io.msgbatch; test_fast_path_bytes_equal_typestore)
        from roadcalc_ros.io.mcapwrite import write_records
        write_records(self, conn, ns, records)

    # -- wrenches -----------------------------------------------------------------------------
    def append_wrenches(self, wheel: str, t, wrench) -> None:
        """Append samples of one wheel to ``/spindle/<wheel>/wrench``.

        Parameters
        ----------
        wheel : str
            One of :data:`WHEELS`.
        t : array_like, shape (m,)
            Sample times [s].
        wrench : array_like, shape (m, 6)
            ``[Fx, Fy, Fz, Mx, My, Mz]`` [N, N m], force and torque of the tire on the spindle.
        """
        self._emit_wrenches(*self._prep_wrenches(wheel, t, wrench))

    def _prep_wrenches(self, wheel, t, wrench):
        topic = wrench_topic(self._wheel(wheel))
        ns = self._stamps(topic, t)
        return wheel, topic, ns, self._vec6(topic, wheel, "wrench", wrench, ns.shape[0], WRENCH_CHANNELS)

    def _emit_wrenches(self, wheel, topic, ns, arr):
        conn = self._conn(topic, WRENCH_TYPE)
        self._commit(topic, ns)
        T = self._store.types
        WS, Wr, V = T[WRENCH_TYPE], T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/Vector3"]
        frame = f"{wheel}_spindle"

        def build(i):
            row = arr[i].tolist()
            return WS(
                header=self._header(int(ns[i]), frame),
                wrench=Wr(force=V(x=row[0], y=row[1], z=row[2]), torque=V(x=row[3], y=row[4], z=row[5])),
            )

        self._write_fixed(conn, WRENCH_TYPE, ns, arr, build, cache=True)

    def write_wrenches(self, t, wrench) -> None:
        """Write all four wheels' spindle loads (``/spindle/<w>/wrench``, WrenchStamped).

        Parameters
        ----------
        t : array_like, shape (n,)
            Sample times [s], shared by the wheels.
        wrench : dict[str, array_like of shape (n, 6)] or array_like of shape (4, n, 6)
            Per wheel ``[Fx, Fy, Fz, Mx, My, Mz]`` [N, N m].
        """
        # all wheels are checked before any is written
        for args in [self._prep_wrenches(w, t, x) for w, x in self._per_wheel("wrench", wrench).items()]:
            self._emit_wrenches(*args)

    # -- spindle states -----------------------------------------------------------------------
    def append_states(self, wheel: str, t, pos, vel, acc) -> None:
        """Append samples of one wheel to ``/spindle/<wheel>/state`` (SpindleState).

        Parameters
        ----------
        wheel : str
        t : array_like, shape (m,)
            Sample times [s].
        pos, vel, acc : array_like, shape (m, 6)
            Spindle position [m, rad], velocity [m/s, rad/s], acceleration [m/s^2, rad/s^2].
        """
        self._emit_states(*self._prep_states(wheel, t, pos, vel, acc))

    def _prep_states(self, wheel, t, pos, vel, acc):
        topic = state_topic(self._wheel(wheel))
        ns = self._stamps(topic, t)
        n = ns.shape[0]
        p = self._vec6(topic, wheel, "position", pos, n, VECTOR_CHANNELS)
        v = self._vec6(topic, wheel, "velocity", vel, n, VECTOR_CHANNELS)
        a = self._vec6(topic, wheel, "acceleration", acc, n, VECTOR_CHANNELS)
        return wheel, topic, ns, p, v, a

    def _emit_states(self, wheel, topic, ns, p, v, a):
        conn = self._conn(topic, STATE_TYPE)
        self._commit(topic, ns)
        S = self._store.types[STATE_TYPE]
        frame = f"{wheel}_spindle"

        def build(i):
            return S(header=self._header(int(ns[i]), frame), wheel=wheel,
                     position=p[i], velocity=v[i], acceleration=a[i])

        self._write_fixed(conn, STATE_TYPE, ns, np.hstack([p, v, a]), build, cache=True)

    def write_states(self, t, pos, vel, acc) -> None:
        """Write all four wheels' spindle motion (``/spindle/<w>/state``).

        Parameters
        ----------
        t : array_like, shape (n,)
        pos, vel, acc : dict[str, array_like of shape (n, 6)] or array_like of shape (4, n, 6)
        """
        P, V, A = (self._per_wheel(name, x) for name, x in (("pos", pos), ("vel", vel), ("acc", acc)))
        for args in [self._prep_states(w, t, P[w], V[w], A[w]) for w in WHEELS]:
            self._emit_states(*args)

    # -- road profiles ------------------------------------------------------------------------
    def append_profiles(self, wheel: str, t, u) -> None:
        """Append samples of one wheel to ``/road/<wheel>/profile`` (RoadProfile).

        Parameters
        ----------
        wheel : str
        t : array_like, shape (m,)
        u : array_like, shape (m, 6)
            Virtual road profile u_j [m, m, m, rad, rad, rad].
        """
        self._emit_profiles(*self._prep_profiles(wheel, t, u))

    def _prep_profiles(self, wheel, t, u):
        topic = profile_topic(self._wheel(wheel))
        ns = self._stamps(topic, t)
        return wheel, topic, ns, self._vec6(topic, wheel, "displacement", u, ns.shape[0], VECTOR_CHANNELS)

    def _emit_profiles(self, wheel, topic, ns, d):
        conn = self._conn(topic, PROFILE_TYPE)
        self._commit(topic, ns)
        R = self._store.types[PROFILE_TYPE]
        frame = f"{wheel}_spindle"

        def build(i):
            return R(header=self._header(int(ns[i]), frame), wheel=wheel, displacement=d[i])

        self._write_fixed(conn, PROFILE_TYPE, ns, d, build, cache=True)

    def write_profiles(self, t, u) -> None:
        """Write all four wheels' virtual road profiles (``/road/<w>/profile``).

        Parameters
        ----------
        t : array_like, shape (n,)
        u : dict[str, array_like of shape (n, 6)] or array_like of shape (4, n, 6)
        """
        for args in [self._prep_profiles(w, t, x) for w, x in self._per_wheel("u", u).items()]:
            self._emit_profiles(*args)

    # -- generic ------------------------------------------------------------------------------
    def write_samples(self, topic: str, msgtype: str, t, fields: Mapping[str, Any]) -> None:
        """Write n messages of any type known to the typestore (e.g. ``/truth/...`` topics).

        Parameters
        ----------
        topic : str
        msgtype : str
            E.g. ``"geometry_msgs/msg/PointStamped"``, ``"std_msgs/msg/Float64MultiArray"``.
        t : array_like, shape (n,)
            Sample times [s]: the log time, and ``header.stamp`` when the type has a
            ``std_msgs/Header header`` (unless ``fields`` gives ``header.stamp`` itself, which it
            must not).
        fields : dict[str, value]
            Keyed by dotted field path (``"point.z"``, ``"header.frame_id"``, ``"data"``). A value
            is a constant (str or number, the same in every message) or an array whose first axis
            has length n (shape (n,) for scalars, (n, k) for arrays and sequences). Fields not
            given keep their zero defaults.
        """
        store = self._store
        if msgtype not in store.fielddefs:
            raise BagError(f"{self.path}: topic {topic}: message type {msgtype!r} unknown to the typestore")
        ns = self._stamps(topic, t)
        n = ns.shape[0]
        header = _has_header(store, msgtype)
        leaves = dict(_leaves(store, msgtype))
        getters: dict[str, Callable[[int], Any]] = {}
        for key, value in fields.items():
            if key not in leaves or (header and key.startswith("header.stamp")):
                raise BagError(
                    f"{self.path}: topic {topic}: fields[{key!r}] is not a leaf field of {msgtype} "
                    f"(leaves: {', '.join(p for p in leaves if not p.startswith('header.stamp'))})"
                )
            getters[key] = self._field_getter(topic, key, leaves[key], value, n)
        conn = self._conn(topic, msgtype)
        self._commit(topic, ns)
        floats = self._fixed_floats(msgtype, fields, n) if header else None
        if floats is not None:  # the package's per-sample types: one template, numpy-filled
            self._write_fixed(conn, msgtype, ns, floats,
                              lambda i: self._build(msgtype, "", getters, i, int(ns[i])))
            return
        ser, write = store.serialize_cdr, self._writer.write
        for i, k in enumerate(ns.tolist()):
            msg = self._build(msgtype, "", getters, i, k if header else None)
            write(conn, k, ser(msg, msgtype))

    append_samples = write_samples

    def copy_topics(self, source, topics: Iterable[str] | None = None) -> dict[str, int]:
        """Copy topics of the bag ``source`` into this bag, message bytes and log times as they
        are (default: every topic). Returns the messages copied per topic."""
        source = Path(source)
        reader = _open_reader(source)
        try:
            types = _topic_types(reader)
            wanted = list(types) if topics is None else list(topics)
            for topic in wanted:
                if topic not in types:
                    raise BagError(f"{source}: topic {topic} missing")
                if types[topic] not in self._store.fielddefs:
                    _register_from_bag(self._store, reader, source, topic)
            raws = _read_raw(reader, source, wanted)
        finally:
            reader.close()
        out = {}
        for topic in wanted:
            conn = self._conn(topic, types[topic])
            ns = np.array([k for k, _ in raws[topic]], dtype=np.int64)
            if self.validate and ns.size and (np.diff(ns) < 0).any():
                raise BagError(f"{source}: topic {topic}: log times not in order")
            for k, raw in raws[topic]:
                self._writer.write(conn, k, raw)
            if ns.size:
                self._last[topic] = int(ns[-1])
            out[topic] = len(raws[topic])
        return out

    @property
    def typestore(self):
        """The typestore the writer serialises with (its ``types`` build messages)."""
        return self._store

    def write_messages(self, topic: str, msgtype: str, t, build: Callable[[int, Any], Any]) -> None:
        """Write n messages built one by one: ``build(i, header)`` returns message ``i`` given
        its ``std_msgs/Header`` (stamp ``t[i]``, empty frame_id) - for types whose layout is not
        fixed (e.g. ``sensor_msgs/JointState`` with its name strings)."""
        ns = self._stamps(topic, t)
        conn = self._conn(topic, msgtype)
        ser, write = self._store.serialize_cdr, self._writer.write
        built = [build(i, self._header(k, "")) for i, k in enumerate(ns.tolist())]
        rows = self._encode_built(msgtype, built, ns) if _FAST_PATH and built else None
        if rows is not None:          # one layout: numpy rows, the same bytes
            self._commit(topic, ns)
            from roadcalc_ros.io.mcapwrite import write_rows
            write_rows(self, conn, ns, rows)
            return
        msgs = [ser(m, msgtype) for m in built]
        self._commit(topic, ns)
        for k, raw in zip(ns.tolist(), msgs):
            write(conn, k, raw)

    def _encode_built(self, msgtype: str, msgs: list, ns: np.ndarray):
        """CDR rows (n, size) of the built messages ``msgs`` when they share one layout (every
        field but the stamp and the float64 equal to message 0's; :func:`_float_slots`),
        checked against the typestore on the first and the last; None otherwise."""
        store = self._store
        if sys.byteorder != "little" or not _has_header(store, msgtype):
            return None
        try:
            leaves = [(p, d) for p, d in _leaves(store, msgtype) if not p.startswith("header.stamp.")]
            found = _float_slots(store, msgtype, msgs[0], leaves, True)
            if found is None:
                return None
            template, slots, _ = found
            n = len(msgs)
            buf = np.tile(template, (n, 1))
            for key, desc in leaves:
                get = _getter(key)
                v0 = get(msgs[0])
                if key in slots:
                    offs = slots[key]
                    if desc[0] == Nodetype.BASE:
                        vals = np.array([get(m) for m in msgs], dtype="<f8").reshape(n, 1)
                    else:
                        cols = [get(m) for m in msgs]
                        if any(len(c) != len(offs) for c in cols):
                            return None
                        vals = np.array(cols, dtype="<f8").reshape(n, len(offs))
                    for j, pos in enumerate(offs):
                        buf[:, pos:pos + 8] = vals[:, j:j + 1].view(np.uint8)
                elif isinstance(v0, np.ndarray):
                    if any(not np.array_equal(get(m), v0) for m in msgs):
                        return None
                elif any(get(m) != v0 for m in msgs):
                    return None
            buf[:, 4:8] = (ns // _NS).astype("<i4").view(np.uint8).reshape(n, 4)
            buf[:, 8:12] = (ns % _NS).astype("<u4").view(np.uint8).reshape(n, 4)
            ser = store.serialize_cdr
            for i in {0, n - 1}:
                if buf[i].tobytes() != bytes(ser(msgs[i], msgtype)):
                    return None
            return buf
        except Exception:
            return None

    @staticmethod
    def _fixed_floats(msgtype: str, fields: Mapping[str, Any], n: int):
        """(n, k) float64 of a fixed-layout type (:data:`_FIXED_FIELDS`) from ``fields``, or None
        when the fast path does not apply (unknown type, or a non-float field that varies)."""
        spec = _FIXED_FIELDS.get(msgtype)
        if spec is None or n == 0:
            return None
        names = {key for key, _ in spec}
        if any(key not in names and not isinstance(v, (str, int, float)) for key, v in fields.items()):
            return None  # a per-sample non-float field: the template would not be constant
        cols = []
        for key, k in spec:
            v = fields.get(key, 0.0)
            a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,) if k == 1 else (n, k))
            cols.append(a.reshape(n, k))
        return np.concatenate(cols, axis=1)

    def _field_getter(self, topic, key, desc, value, n) -> Callable[[int], Any]:
        where = f"{self.path}: topic {topic}: fields[{key!r}]"
        node, detail = desc
        if node == Nodetype.BASE:
            typ = detail[0]
            if typ == "string":
                if isinstance(value, str):
                    return lambda i: value
                vals = [str(v) for v in value]
                if len(vals) != n:
                    raise BagError(f"{where}: {len(vals)} strings for {n} samples")
                return lambda i: vals[i]
            conv = float if typ.startswith("float") else bool if typ == "bool" else int
            arr = np.asarray(value)
            if arr.ndim == 0:
                c = conv(arr)
                return lambda i: c
            if arr.shape != (n,):
                raise BagError(f"{where}: shape {arr.shape}, expected ({n},) or a constant")
            self._finite(where, arr)
            # converted when asked for (a fixed-layout type asks for two samples only)
            return lambda i: conv(arr[i].item())
        sub, count = detail
        if sub[0] != Nodetype.BASE or sub[1][0] == "string":
            raise BagError(f"{where}: only arrays/sequences of numbers are supported")
        dtype = _NUMPY_TYPES[sub[1][0]]
        if isinstance(value, (list, tuple)) and value and np.ndim(value[0]) == 1 and len(value) == n \
                and len({len(v) for v in value}) > 1:
            rows = [np.ascontiguousarray(v, dtype=dtype) for v in value]  # ragged sequences
        else:
            arr = np.ascontiguousarray(value, dtype=dtype)
            if arr.ndim == 1:
                arr = np.broadcast_to(arr, (n, arr.shape[0]))
            if arr.ndim != 2 or arr.shape[0] != n:
                raise BagError(f"{where}: shape {arr.shape}, expected ({n}, k) or (k,)")
            arr = np.ascontiguousarray(arr)
            # the checks of the per-row loop below at once (same messages: the first bad row)
            if n and ((node == Nodetype.ARRAY and arr.shape[1] != count)
                      or (node == Nodetype.SEQUENCE and count and arr.shape[1] > count)):
                rows = [arr[0]]
            elif self.validate and arr.dtype.kind == "f" and not np.isfinite(arr).all():
                i = int(np.argmax(~np.isfinite(arr).all(axis=1)))
                rows = [None] * i + [arr[i]]
            else:
                return lambda i: arr[i]
        for i, r in enumerate(rows):
            if r is None:
                continue
            if node == Nodetype.ARRAY and r.shape[0] != count:
                raise BagError(f"{where}: sample {i} has {r.shape[0]} values, the field holds {count}")
            if node == Nodetype.SEQUENCE and count and r.shape[0] > count:
                raise BagError(f"{where}: sample {i} has {r.shape[0]} values, bound is {count}")
            self._finite(f"{where} sample {i}", r)
        return lambda i: rows[i]

    def _finite(self, where: str, arr: np.ndarray) -> None:
        if self.validate and arr.dtype.kind == "f":
            bad = ~np.isfinite(arr)
            if bad.any():
                j = int(np.argmax(bad))
                raise BagError(f"{where}: non-finite value {arr.flat[j]} at index {j}")

    def _build(self, msgtype: str, prefix: str, getters, i: int, stamp_ns: int | None):
        store = self._store
        kwargs = {}
        for name, desc in store.fielddefs[msgtype][1]:
            path = prefix + name
            if path in getters:
                kwargs[name] = getters[path](i)
            elif path == "header.stamp" and stamp_ns is not None:
                kwargs[name] = self._Time(sec=stamp_ns // _NS, nanosec=stamp_ns % _NS)
            elif desc[0] == Nodetype.NAME:
                kwargs[name] = self._build(desc[1], path + ".", getters, i, stamp_ns)
            else:
                kwargs[name] = _default(store, desc)
        return store.types[msgtype](**kwargs)


def _default(store, desc):
    """Zero value of a field descriptor."""
    node, detail = desc
    if node == Nodetype.BASE:
        typ = detail[0]
        return "" if typ == "string" else False if typ == "bool" else 0.0 if typ.startswith("float") else 0
    if node == Nodetype.NAME:
        return store.types[detail](**{n: _default(store, d) for n, d in store.fielddefs[detail][1]})
    sub, count = detail
    if sub[0] == Nodetype.BASE and sub[1][0] != "string":
        return np.zeros(count if node == Nodetype.ARRAY else 0, dtype=_NUMPY_TYPES[sub[1][0]])
    if node == Nodetype.ARRAY:
        return [_default(store, sub) for _ in range(count)]
    return []

