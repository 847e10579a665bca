"""``roadcalc repair``: recover the complete messages of a bag whose MCAP file is truncated (a
killed logger, a lost power supply), lacks its summary, or whose ``metadata.yaml`` is missing.

The MCAP file is walked record by record from the start (MCAP spec: opcode, uint64 length,
content); each complete record is decoded with mcap's :class:`~mcap.stream_reader.StreamReader`.

* a complete chunk is kept when its CRC matches (``uncompressed_crc`` 0 = not computed: kept);
  one with a wrong CRC is dropped and reported;
* the cut chunk (the file ends inside it): when uncompressed, its complete records are kept
  (a chunk is a sequence of records, so each complete one is usable); a compressed one cannot be
  decoded and is dropped;
* messages whose channel record was lost are dropped (counted);
* the summary section is not needed: the repaired bag is written anew (counts in metadata.yaml
  rewritten by the writer) and marked partial with the reason (``custom_data
  roadcalc_ros.partial``, as every partial output of the suite).

The original is never modified: the result goes to a new bag (default ``<BAG>_repaired``).
"""
from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["RepairError", "RepairResult", "scan_mcap", "repair_bag"]

MAGIC = b"\x89MCAP0\r\n"
_HDR = struct.Struct("<BQ")          # opcode, record length
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END, OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0F, 0x02
#: fixed part of a chunk record: start, end, uncompressed size (uint64), crc (uint32), then the
#: compression string (uint32 length + bytes) and the records (uint64 length + bytes)
_CHUNK_FIXED = struct.Struct("<QQQI")


_NAMES = {0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message",
          0x06: "chunk", 0x07: "message index", 0x08: "chunk index", 0x09: "attachment",
          0x0A: "attachment index", 0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index",
          0x0E: "summary offset", 0x0F: "data end"}


class RepairError(ValueError):
    """Nothing recoverable, or not an MCAP bag (one line naming the file)."""


@dataclass
class RepairResult:
    """What :func:`scan_mcap` found: schemas and channels by id, the complete messages in file
    order ``(channel_id, log_time, publish_time, sequence, data)`` and what was lost."""
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    complete: bool = False          # the file had its footer and magic (nothing cut)
    size: int = 0


def _records(buf: bytes, *, emit_chunks: bool = False):
    """The records of ``buf`` (a sequence of complete records) through mcap's StreamReader."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    out = []
    if not buf:
        return out
    reader = StreamReader(io.BytesIO(buf), skip_magic=True, emit_chunks=emit_chunks)
    try:
        for r in reader.records:
            out.append(r)
    except EndOfFile:          # the end of the buffer: every record in it was read
        pass
    return out


def _split(buf: bytes, base: int = 0):
    """Complete top-level records of ``buf``: list of (offset, opcode, end) and the offset of the
    first incomplete one (== len(buf) when none)."""
    out = []
    pos = 0
    n = len(buf)
    while pos + _HDR.size <= n:
        op, length = _HDR.unpack_from(buf, pos)
        end = pos + _HDR.size + length
        if end > n:
            break
        out.append((pos, op, end))
        pos = end
    return out, pos


_MSG = struct.Struct("<HIQQ")        # channel id, sequence, log time, publish time


def _take_records(res: RepairResult, buf) -> None:
    """The complete records of a chunk's record area: messages decoded directly (the bulk),
    schemas and channels through StreamReader."""
    buf = memoryview(buf)
    recs, _ = _split(buf)
    for off, op, end in recs:
        if op == OP_MESSAGE:
            cid, seq, log_time, pub = _MSG.unpack_from(buf, off + _HDR.size)
            res.messages.append((cid, log_time, pub, seq, bytes(buf[off + _HDR.size + _MSG.size:end])))
        elif op in (OP_SCHEMA, OP_CHANNEL):
            _take(res, _records(bytes(buf[off:end])), "")


def _take(res: RepairResult, recs, where: str) -> None:
    from mcap.records import Channel, Message, Schema

    for r in recs:
        if isinstance(r, Schema):
            res.schemas[r.id] = r
        elif isinstance(r, Channel):
            res.channels[r.id] = r
        elif isinstance(r, Message):
            res.messages.append((r.channel_id, r.log_time, r.publish_time, r.sequence, bytes(r.data)))


def _chunk_parts(body: bytes):
    """(fixed fields, compression, records offset, records length) of a chunk body (possibly cut);
    None when even the chunk's header is incomplete."""
    if len(body) < _CHUNK_FIXED.size + 4:
        return None
    start, end, usize, crc = _CHUNK_FIXED.unpack_from(body, 0)
    (clen,) = struct.unpack_from("<I", body, _CHUNK_FIXED.size)
    p = _CHUNK_FIXED.size + 4
    if len(body) < p + clen + 8:
        return None
    compression = body[p:p + clen].decode("utf-8", "replace")
    (rlen,) = struct.unpack_from("<Q", body, p + clen)
    return (start, end, usize, crc), compression, p + clen + 8, rlen


def scan_mcap(data: bytes, name: str = "MCAP") -> RepairResult:
    """Walk an MCAP file's bytes (possibly cut anywhere) and collect what is complete."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk

    res = RepairResult(size=len(data))
    if len(data) < len(MAGIC):
        if MAGIC.startswith(data):
            res.problems.append(f"file ends inside the start magic ({len(data)} bytes)")
            return res
        raise RepairError(f"{name}: not an MCAP file (no MCAP magic)")
    if data[:len(MAGIC)] != MAGIC:
        raise RepairError(f"{name}: not an MCAP file (no MCAP magic)")
    body = memoryview(data)[len(MAGIC):]
    recs, stop = _split(body)
    chunks = dropped = 0
    for off, op, end in recs:
        rec = bytes(body[off:end])
        where = f"byte {len(MAGIC) + off}"
        if op == OP_CHUNK:
            try:
                (chunk,) = _records(rec, emit_chunks=True)
                assert isinstance(chunk, Chunk)
                raw = _decompress(chunk)
                if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
                    raise McapError(f"CRC mismatch: stored {chunk.uncompressed_crc:08x}, "
                                    f"computed {zlib.crc32(raw):08x}")
                _take_records(res, raw)
                chunks += 1
            except Exception as exc:   # a damaged chunk: dropped, the rest kept
                dropped += 1
                res.problems.append(f"chunk at {where} dropped ({type(exc).__name__}: {exc})")
        elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            try:
                _take(res, _records(rec), where)
            except Exception as exc:
                res.problems.append(f"record at {where} dropped ({type(exc).__name__}: {exc})")
        elif op == OP_FOOTER:
            tail = bytes(body[end:end + len(MAGIC)])
            res.complete = tail == MAGIC
            if not res.complete:
                res.problems.append("end magic missing after the footer")
            break
        # DataEnd, indexes, statistics, summary offsets: rebuilt by the writer
    else:
        cut = len(MAGIC) + stop
        if stop >= len(body):
            res.problems.append(f"file ends at byte {cut} without summary and footer")
        elif stop + _HDR.size > len(body):
            res.problems.append(f"file cut at byte {len(data)} inside a record header (record "
                                f"at byte {cut})")
        else:
            op, length = _HDR.unpack_from(body, stop)
            what = _NAMES.get(op, f"record (opcode 0x{op:02x})")
            text = (f"file cut at byte {len(data)} inside a {what} at byte {cut} "
                    f"({len(data) - cut} of {_HDR.size + length} bytes)")
            if op == OP_CHUNK:
                text += _salvage_cut_chunk(res, bytes(body[stop + _HDR.size:]))
            res.problems.append(text)
    res.problems.insert(0, f"{chunks} complete chunks kept" + (f", {dropped} dropped" if dropped else ""))
    return res


def _decompress(chunk) -> bytes:
    if chunk.compression == "":
        return bytes(chunk.data)
    if chunk.compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(chunk.data)
    raise ValueError(f"unknown compression {chunk.compression!r}")


def _salvage_cut_chunk(res: RepairResult, body: bytes) -> str:
    """Complete records of the cut chunk (uncompressed only); the text added to the reason."""
    parts = _chunk_parts(body)
    if parts is None:
        return "; the chunk's header is cut: nothing of it kept"
    _, compression, roff, _ = parts
    if compression:
        return f"; the cut chunk is {compression}-compressed: dropped"
    recs, _ = _split(body[roff:])
    before = len(res.messages)
    _take_records(res, body[roff:roff + (recs[-1][2] if recs else 0)])
    return f"; {len(res.messages) - before} complete messages of the cut chunk kept"


def _find_mcap(bag: Path) -> tuple[list[Path], Path | None]:
    """(MCAP files, bag directory or None) for a bag directory or an MCAP path."""
    if bag.is_file():
        return [bag], None
    if not bag.is_dir():
        raise RepairError(f"{bag}: no such bag directory or MCAP file")
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise RepairError(f"{bag}: no .mcap file")
    return files, bag


def _old_custom_data(bag_dir: Path | None) -> dict:
    if bag_dir is None or not (bag_dir / "metadata.yaml").is_file():
        return {}
    import yaml
    try:
        meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())
        data = meta["rosbag2_bagfile_information"].get("custom_data") or {}
        return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}
    except Exception:
        return {}


def repair_bag(bag, output, *, overwrite: bool = False) -> dict:
    """Write the recoverable messages of ``bag`` (directory or MCAP file) to the bag ``output``;
    returns a summary (counts per topic, problems, reason)."""
    from rosbags.typesys import get_types_from_msg

    from roadcalc_ros.io.bags import PARTIAL_KEY, _Writer, typestore
    from roadcalc_ros.io.outputs import AtomicOutput, check_output

    bag = Path(bag)
    mcaps, bag_dir = _find_mcap(bag)
    out = check_output(output, [bag, *mcaps], overwrite=overwrite)
    had_meta = bag_dir is not None and (bag_dir / "metadata.yaml").is_file()
    scans = []
    for mcap in mcaps:              # a bag may hold several storage files (e.g. sensors)
        res = scan_mcap(mcap.read_bytes(), str(mcap))
        lost = sum(1 for m in res.messages if m[0] not in res.channels)
        if lost:
            res.problems.append(f"{lost} messages dropped: their channel record was lost")
        scans.append((mcap, res))
    if not any(m[0] in r.channels for _, r in scans for m in r.messages):
        raise RepairError(f"{bag}: nothing to recover: no complete message ("
                          + "; ".join(p for _, r in scans for p in r.problems) + ")")
    reasons = []
    for mcap, res in scans:
        name = mcap.name if len(scans) > 1 else ""
        pre = f"{name}: " if name else ""
        if not res.complete:
            reasons.append(f"repaired by roadcalc repair: {pre}MCAP truncated: " + "; ".join(res.problems))
        elif not had_meta:
            reasons.append(f"repaired by roadcalc repair: {pre}metadata.yaml was missing (rebuilt from the MCAP)")
        else:
            reasons.append(f"repaired by roadcalc repair: {pre}" + "; ".join(res.problems))
    old = _old_custom_data(bag_dir)
    if old.get(PARTIAL_KEY):
        reasons.insert(0, old[PARTIAL_KEY])
    store = typestore()
    counts: dict[str, int] = {}
    with AtomicOutput(out, overwrite=overwrite) as dest:
        writer = _Writer(dest.path, version=9, storage_plugin=_storage_mcap())
        writer.open()
        conns = {}
        topics_done = {}
        for fi, (_mcap, res) in enumerate(scans):
            for cid, ch in sorted(res.channels.items()):
                schema = res.schemas.get(ch.schema_id)
                msgtype = schema.name if schema is not None else None
                if msgtype is None:
                    continue
                if msgtype not in store.fielddefs and schema.data:
                    try:
                        store.register(get_types_from_msg(schema.data.decode(), msgtype))
                    except Exception:
                        pass
                if msgtype not in store.fielddefs:
                    res.problems.append(f"channel {ch.topic}: type {msgtype} unknown, dropped")
                    continue
                if ch.topic not in topics_done:
                    topics_done[ch.topic] = writer.add_connection(ch.topic, msgtype, typestore=store)
                conns[(fi, cid)] = topics_done[ch.topic]
        for fi, (_mcap, res) in enumerate(scans):
            for cid, log_time, _pub, _seq, raw in res.messages:
                conn = conns.get((fi, cid))
                if conn is None:
                    continue
                writer.write(conn, log_time, raw)
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
        for k, v in old.items():
            if k != PARTIAL_KEY:
                writer.set_custom_data(k, v)
        reason = "; ".join(reasons)
        writer.set_custom_data(PARTIAL_KEY, reason)
        writer.close()
        dest.commit()
    return {"input": str(bag), "output": str(out), "counts": counts, "reason": reason,
            "messages": sum(counts.values()), "complete": all(r.complete for _, r in scans),
            "size": sum(r.size for _, r in scans)}


def _storage_mcap():
    from rosbags.rosbag2 import StoragePlugin
    return StoragePlugin.MCAP
