"""Content-addressed cache of a campaign on shared storage.

A task's key is the SHA-256 of everything its result depends on: the content of its input bags
(:func:`bag_digest`), the merged vehicle parameters, the surrogate, the metric settings, the keys
of the tasks it consumes and :func:`code_digest` (the source of the packages that compute
results). A finished task leaves ``<kind>/<key>.json`` (its small record) and, for an inversion,
the profile bag ``invert/<key>/``; the record is written last, atomically (temporary file in the
same folder + ``os.replace``), so it is the commit mark: a task killed at any point leaves either
no record (it runs again) or a complete one. Two workers that compute the same key (a task re-run
after its worker died) write the same content; the second rename finds the first one's result and
keeps it.

Layout under the cache root::

    invert/<key>.json, invert/<key>/          one per event (steps 1 + 2)
    simulate/<key>.json, simulate/<key>/      one per event x vehicle (bag only when validated)
    validate/<key>.json                       one per measured variant drive
    inputs/<sha>.yaml                         vehicles and surrogate as the workers read them
    digests/<sha>.txt                         memo of bag digests (by path, size, mtime)
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path

__all__ = ["code_digest", "digest", "bag_digest", "write_json_atomic", "read_record",
           "write_input_yaml", "publish_dir"]

#: the sources that decide a task's numbers (package-relative globs): core, io and the campaign's
#: task and cache modules -- not the command line, the nodes, or the campaign's planning and report
CODE_SOURCES = ("core/**/*.py", "io/**/*.py", "campaign/tasks.py", "campaign/cache.py")


@functools.lru_cache(maxsize=None)
def code_digest() -> str:
    """SHA-256 of the files of :data:`CODE_SOURCES` (names and contents)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pattern in CODE_SOURCES:
        for p in sorted(root.glob(pattern)):
            h.update(str(p.relative_to(root)).encode() + b"\0")
            h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


def digest(obj) -> str:
    """SHA-256 of a JSON-able object (keys sorted; floats by repr: exact)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _file_sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def bag_digest(bag, cache_root=None) -> str:
    """SHA-256 of a bag directory's files (names and contents).

    With ``cache_root`` the digest is remembered under ``digests/`` by (path, name, size,
    mtime_ns) of every file, so a rerun does not read unchanged bags again.
    """
    bag = Path(bag)
    if not bag.is_dir():
        from roadcalc_ros.io.bags import BagError
        raise BagError(f"{bag}: not a bag directory")
    files = sorted(p for p in bag.iterdir() if p.is_file())
    stat_id = digest([str(bag.resolve())] + [[p.name, p.stat().st_size, p.stat().st_mtime_ns]
                                             for p in files])
    memo = None if cache_root is None else Path(cache_root) / "digests" / f"{stat_id}.txt"
    if memo is not None and memo.is_file():
        text = memo.read_text().strip()
        if len(text) == 64:
            return text
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() + b"\0" + _file_sha(p).encode() + b"\0")
    out = h.hexdigest()
    if memo is not None:
        write_text_atomic(memo, out + "\n")
    return out


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)            # readable by every worker's user (mkstemp gives 0600)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json_atomic(path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, sort_keys=True, indent=1, allow_nan=True) + "\n")


def read_record(path) -> dict | None:
    """A task's record, or None when absent or unreadable (then the task runs again)."""
    try:
        with open(path) as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def write_input_yaml(cache_root, data: dict) -> Path:
    """A vehicle or surrogate as a YAML file under ``inputs/`` named by its content (what the
    workers load: they read exactly the parameters that went into the keys)."""
    import yaml

    path = Path(cache_root) / "inputs" / f"{digest(data)}.yaml"
    if not path.is_file():
        write_text_atomic(path, yaml.safe_dump(json.loads(json.dumps(data, default=str)),
                                               sort_keys=True))
    return path


def scratch_path(final: Path) -> Path:
    """A private path next to ``final`` for one writer (hidden, unique)."""
    return final.parent / f".{final.name}.{uuid.uuid4().hex[:12]}.part"


def publish_dir(part: Path, final: Path) -> None:
    """Move a finished directory into place; when another writer was first, keep theirs (the
    content is the same by construction of the key)."""
    try:
        os.rename(part, final)
    except OSError:
        if not final.is_dir():
            raise
        shutil.rmtree(part, ignore_errors=True)
