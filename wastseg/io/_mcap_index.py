"""A lazy index of an MCAP file: where every message is, without decompressing chunks.

Built from the footer, the summary section (schemas, channels, chunk indexes, statistics,
metadata indexes) and the message-index records that follow each chunk. When the summary is
missing or damaged (a recorder that crashed mid-write), the data section is scanned record by
record instead; complete chunks stay readable and only the chunks whose message indexes are
missing, or that hold the channel definitions, are decompressed.

Reading a message later decompresses only the chunk holding it (CRC checked, LRU cached).
All file reads are ``os.pread``, so several threads can read one index at once.
Private module: the public reader is :mod:`wastseg.io.recording`.
"""

from __future__ import annotations

import io
import os
import struct
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32  # same CRC-32 as zlib's, ~9x faster (ISA-L)
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from wastseg.errors import RecordingError

MAGIC: Final = b"\x89MCAP0\r\n"
_REC_HEAD: Final = struct.Struct("<BQ")  # opcode, record length
_FOOTER_LEN: Final = 1 + 8 + 20  # opcode + length + (summary_start, summary_offset_start, crc)
_MSG_HEAD: Final = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD: Final = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
_UNCHUNKED: Final = "messages outside chunks"
#: Location ``chunk`` value of a message that is not inside a chunk (offset is a file offset).
UNCHUNKED: Final = -1


class ChunkError(RecordingError):
    """A chunk cannot be read; ``problem`` completes "chunk at offset N ..."."""

    def __init__(self, path: Path, offset: int, problem: str) -> None:
        self.offset, self.problem = offset, problem
        super().__init__(f"{path}: chunk at offset {offset} {problem}")


class _StrictStream(ReadDataStream):
    """mcap's record reader, but a short read is an error instead of silently short data."""

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def _parse(cls: type, body: bytes | memoryview):  # noqa: ANN202
    return cls.read(_StrictStream(io.BytesIO(body)))


@dataclass
class ChunkInfo:
    """Where one chunk is and how its payload is stored."""

    start: int  # file offset of the chunk record
    length: int  # whole record, opcode and length included
    compression: str
    uncompressed_size: int
    start_ns: int = 0
    end_ns: int = 0
    index_start: int = 0  # file offset of the message-index records after it (0 = none)
    index_length: int = 0


@dataclass
class ChannelMessages:
    """Every message of one channel, in log-time order."""

    log_time: np.ndarray  # int64 ns
    chunk: np.ndarray  # int32 index into McapIndex.chunks, or UNCHUNKED
    offset: np.ndarray  # int64 offset in the decompressed chunk (or in the file)

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass
class McapIndex:
    """What is in an MCAP file and where; see the module docstring."""

    path: Path
    size: int
    header: Header
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: list[ChunkInfo] = field(default_factory=list)
    messages: dict[int, ChannelMessages] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    summary_complete: bool = True
    warnings: list[str] = field(default_factory=list)
    chunks_skipped: list[int] = field(default_factory=list)  # file offsets of unusable chunks

    @property
    def compressions(self) -> tuple[str, ...]:
        return tuple(sorted({c.compression or "none" for c in self.chunks}))


# ---------------------------------------------------------------------------------------------
# Building the index
# ---------------------------------------------------------------------------------------------
def build_index(path: Path, fd: int) -> McapIndex:
    """Index the MCAP file open as ``fd``.

    Raises
    ------
    RecordingError
        Empty file, not an MCAP file, or truncated before the header ends.
    """
    size = os.fstat(fd).st_size
    if size == 0:
        raise RecordingError(f"{path}: empty file (0 bytes), not an MCAP recording")
    head = os.pread(fd, len(MAGIC) + _REC_HEAD.size, 0)
    if not head.startswith(MAGIC):
        if MAGIC.startswith(head[: len(MAGIC)]):
            raise RecordingError(f"{path}: truncated inside the MCAP magic ({size} bytes)")
        raise RecordingError(
            f"{path}: not an MCAP file (starts with {head[:8]!r}, expected {MAGIC!r})"
        )
    header, data_start = _read_header(path, fd, size)
    index = McapIndex(path=path, size=size, header=header)
    problem = _read_summary(index, fd, data_start)
    if problem is not None:
        if problem != _UNCHUNKED:  # an unchunked file is scanned as a matter of course
            index.summary_complete = False
            index.warnings.append(f"{path}: {problem}; scanning the data section instead")
        index.schemas.clear()
        index.channels.clear()
        index.chunks.clear()
        index.messages.clear()
        index.metadata.clear()
        _scan(index, fd, data_start)
    return index


def _read_header(path: Path, fd: int, size: int) -> tuple[Header, int]:
    pos = len(MAGIC)
    raw = os.pread(fd, _REC_HEAD.size, pos)
    if len(raw) < _REC_HEAD.size:
        raise RecordingError(f"{path}: truncated inside the MCAP header ({size} bytes)")
    op, length = _REC_HEAD.unpack(raw)
    if op != Opcode.HEADER:
        raise RecordingError(f"{path}: first record is opcode {op:#04x}, not an MCAP header")
    end = pos + _REC_HEAD.size + length
    if end > size:
        raise RecordingError(f"{path}: truncated inside the MCAP header ({size} bytes)")
    try:
        header = _parse(Header, os.pread(fd, length, pos + _REC_HEAD.size))
    except (EndOfFile, UnicodeDecodeError, struct.error) as exc:
        raise RecordingError(f"{path}: unreadable MCAP header ({type(exc).__name__})") from None
    return header, end


def _read_summary(index: McapIndex, fd: int, data_start: int) -> str | None:
    """Fill ``index`` from the footer and summary; return why that failed, or None."""
    size = index.size
    tail_len = _FOOTER_LEN + len(MAGIC)
    if size < data_start + tail_len:
        return "no footer (file truncated?)"
    tail = os.pread(fd, tail_len, size - tail_len)
    if not tail.endswith(MAGIC) or tail[0] != Opcode.FOOTER:
        return "no footer at the end of the file (truncated?)"
    op, length = _REC_HEAD.unpack_from(tail)
    if length != 20:
        return "malformed footer"
    summary_start, _summary_offset_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
    footer_start = size - tail_len
    if summary_start == 0:
        return "no summary section"
    if not data_start <= summary_start <= footer_start:
        return f"footer points outside the file (summary at {summary_start})"
    summary = os.pread(fd, footer_start - summary_start, summary_start)
    if summary_crc != 0:
        crc = crc32(summary + tail[: 1 + 8 + 16])
        if crc != summary_crc:
            return "summary CRC mismatch"
    try:
        chunk_indexes, metadata_indexes, stats = _parse_summary(index, summary)
    except (EndOfFile, UnicodeDecodeError, struct.error, ValueError):
        return "malformed summary section"
    if stats is not None and stats.message_count > 0 and not chunk_indexes:
        return _UNCHUNKED
    if stats is not None and stats.channel_count > len(index.channels):
        return "summary does not list every channel"
    for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.chunk_start_offset + ci.chunk_length > footer_start:
            return f"chunk index points past the data section (chunk at {ci.chunk_start_offset})"
        index.chunks.append(
            ChunkInfo(
                start=ci.chunk_start_offset,
                length=ci.chunk_length,
                compression=ci.compression,
                uncompressed_size=ci.uncompressed_size,
                start_ns=ci.message_start_time,
                end_ns=ci.message_end_time,
                index_start=ci.chunk_start_offset + ci.chunk_length,
                index_length=ci.message_index_length,
            )
        )
    # channel id -> (its message-index entries of each chunk as raw bytes, chunk numbers,
    # entry counts): one array per channel at the end, not one per chunk and channel
    per_channel: dict[int, tuple[list[memoryview], list[int], list[int]]] = {}
    for i, ch in enumerate(index.chunks):
        if ch.index_length == 0:
            return f"chunk at offset {ch.start} has no message index"
        raw = os.pread(fd, ch.index_length, ch.index_start)
        try:
            entries = _message_index_bodies(raw)
        except ValueError:
            return f"malformed message index after the chunk at offset {ch.start}"
        for cid, body in entries:
            bodies, chunk_nos, counts = per_channel.setdefault(cid, ([], [], []))
            bodies.append(body)
            chunk_nos.append(i)
            counts.append(len(body) // 16)
    for cid, (bodies, chunk_nos, counts) in per_channel.items():
        entries_arr = np.frombuffer(b"".join(bodies), dtype="<u8").reshape(-1, 2)
        chunks = np.repeat(np.asarray(chunk_nos, dtype=np.int32), counts)
        index.messages[cid] = _sorted_messages(entries_arr, chunks)
    for mi in metadata_indexes:
        try:
            index.metadata[mi.name] = _read_metadata(fd, mi.offset, mi.length)
        except (EndOfFile, UnicodeDecodeError, struct.error, ValueError):
            index.warnings.append(f"{index.path}: unreadable metadata record {mi.name!r}")
    return None


def _parse_summary(index: McapIndex, summary: bytes):  # noqa: ANN202
    chunk_indexes: list[ChunkIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    stats: Statistics | None = None
    for op, body in _records(summary):
        if op == Opcode.SCHEMA:
            s = _parse(Schema, body)
            index.schemas[s.id] = s
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, body)
            index.channels[c.id] = c
        elif op == Opcode.CHUNK_INDEX:
            chunk_indexes.append(_parse_chunk_index(body))
        elif op == Opcode.METADATA_INDEX:
            metadata_indexes.append(_parse(MetadataIndex, body))
        elif op == Opcode.STATISTICS:
            stats = _parse(Statistics, body)
    return chunk_indexes, metadata_indexes, stats


_CI_HEAD: Final = struct.Struct("<QQQQI")


def _parse_chunk_index(body: memoryview) -> ChunkIndex:
    """mcap's ``ChunkIndex.read`` without its per-field stream reads (a 1 GB file has ~2000)."""
    start, end, offset, length, n_off = _CI_HEAD.unpack_from(body)
    pos = _CI_HEAD.size + n_off
    (index_length, clen) = struct.unpack_from("<QI", body, pos)
    pos += 12
    compression = bytes(body[pos : pos + clen]).decode()
    compressed, uncompressed = struct.unpack_from("<QQ", body, pos + clen)
    return ChunkIndex(
        message_start_time=start,
        message_end_time=end,
        chunk_start_offset=offset,
        chunk_length=length,
        message_index_offsets={},  # not needed: the message indexes are read in one piece
        message_index_length=index_length,
        compression=compression,
        compressed_size=compressed,
        uncompressed_size=uncompressed,
    )


def _read_metadata(fd: int, offset: int, length: int) -> dict[str, str]:
    raw = os.pread(fd, length, offset)
    op, n = _REC_HEAD.unpack_from(raw)
    if op != Opcode.METADATA or n + _REC_HEAD.size != len(raw):
        raise ValueError("not a metadata record")
    return _parse(Metadata, memoryview(raw)[_REC_HEAD.size :]).metadata


def _records(buf: bytes | memoryview):
    """(opcode, body) of each record in ``buf``; ValueError when one runs past the end."""
    view = memoryview(buf)
    pos, n = 0, len(view)
    while pos < n:
        if pos + _REC_HEAD.size > n:
            raise ValueError(f"record header cut at {pos}")
        op, length = _REC_HEAD.unpack_from(view, pos)
        start = pos + _REC_HEAD.size
        if start + length > n:
            raise ValueError(f"record at {pos} runs past the end")
        yield op, view[start : start + length]
        pos = start + length


_MI_HEAD: Final = struct.Struct("<HI")


def _message_index_bodies(raw: bytes) -> list[tuple[int, memoryview]]:
    """Message-index records -> [(channel id, its entries: n x 16 bytes of little-endian
    (log_time, offset) uint64 pairs)]; ValueError when malformed."""
    out = []
    for op, body in _records(raw):
        if op != Opcode.MESSAGE_INDEX:
            continue
        cid, nbytes = _MI_HEAD.unpack_from(body)
        if nbytes % 16 or _MI_HEAD.size + nbytes > len(body):
            raise ValueError("bad message index length")
        out.append((cid, body[_MI_HEAD.size : _MI_HEAD.size + nbytes]))
    return out


def _parse_message_indexes(raw: bytes) -> list[tuple[int, np.ndarray]]:
    """Message-index records -> [(channel id, (n, 2) uint64 [log_time, offset])]."""
    return [
        (cid, np.frombuffer(body, dtype="<u8").reshape(-1, 2))
        for cid, body in _message_index_bodies(raw)
    ]


def _merge(parts: list[tuple[np.ndarray, int]]) -> ChannelMessages:
    entries = np.concatenate([a.reshape(-1, 2) for a, _ in parts])
    chunks = np.concatenate([np.full(len(a), i, np.int32) for a, i in parts])
    return _sorted_messages(entries, chunks)


def _sorted_messages(entries: np.ndarray, chunks: np.ndarray) -> ChannelMessages:
    """(n, 2) uint64 [log_time, offset] entries and their int32 chunks, sorted by log time
    (then chunk, then offset)."""
    times = entries[:, 0].astype(np.int64)
    offsets = entries[:, 1].astype(np.int64)
    order = np.lexsort((offsets, chunks, times))
    return ChannelMessages(times[order], chunks[order], offsets[order])


def _scan(index: McapIndex, fd: int, pos: int) -> None:
    """Linear scan of the data section from ``pos`` (fallback when the summary is unusable)."""
    size, path = index.size, index.path
    uncovered: set[int] = set()  # chunks not (fully) covered by message indexes
    per_chunk: dict[int, list[tuple[int, np.ndarray]]] = {}
    unchunked: dict[int, list[tuple[int, int]]] = {}
    truncated_at: int | None = None
    last_chunk: int | None = None  # the chunk whose message indexes are being read
    while pos < size:
        raw = os.pread(fd, _REC_HEAD.size, pos)
        if len(raw) < _REC_HEAD.size:
            truncated_at = pos
            break
        op, length = _REC_HEAD.unpack(raw)
        body_at = pos + _REC_HEAD.size
        if body_at + length > size or op == 0 or op > 0x7F:
            truncated_at = pos
            break
        if op != Opcode.MESSAGE_INDEX:
            last_chunk = None
        if op == Opcode.CHUNK:
            info = ChunkInfo(
                start=pos, length=_REC_HEAD.size + length, compression="", uncompressed_size=0
            )
            try:
                _fill_chunk_header(info, os.pread(fd, min(length, 4096), body_at))
            except (ValueError, struct.error, UnicodeDecodeError):
                index.warnings.append(f"{path}: malformed chunk at offset {pos}; skipped")
                index.chunks_skipped.append(pos)
            else:
                index.chunks.append(info)
                last_chunk = len(index.chunks) - 1
                uncovered.add(last_chunk)
                info.index_start = pos + info.length
        elif op == Opcode.MESSAGE_INDEX:
            if last_chunk is not None:
                try:
                    entries = _parse_message_indexes(raw + os.pread(fd, length, body_at))
                except ValueError:
                    entries = []
                per_chunk.setdefault(last_chunk, []).extend(entries)
                uncovered.discard(last_chunk)
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
            body = os.pread(fd, length, body_at)
            try:
                _add_definition(index, op, body)
            except (EndOfFile, UnicodeDecodeError, struct.error):
                index.warnings.append(f"{path}: malformed record at offset {pos}; skipped")
        elif op == Opcode.MESSAGE:
            if length >= _MSG_HEAD.size:
                cid, _seq, log_time, _pub = _MSG_HEAD.unpack(os.pread(fd, _MSG_HEAD.size, body_at))
                unchunked.setdefault(cid, []).append((log_time, pos))
        elif op in (Opcode.DATA_END, Opcode.FOOTER):
            break
        pos = body_at + length
    if truncated_at is not None:
        if last_chunk is not None:  # cut inside its message indexes: trust none of them
            uncovered.add(last_chunk)
            per_chunk.pop(last_chunk, None)
        index.warnings.append(
            f"{path}: truncated at byte {truncated_at} of {size}; "
            f"reading the {len(index.chunks)} complete chunk(s) before it"
        )
    per_channel: dict[int, list[tuple[np.ndarray, int]]] = {}
    for i, entries in per_chunk.items():
        for cid, arr in entries:
            per_channel.setdefault(cid, []).append((arr, i))
    # Chunks without message indexes, or needed for channel definitions: decompress and scan.
    cache = ChunkCache(index, fd)
    need_defs = {cid for cid in per_channel if cid not in index.channels}
    for i, info in enumerate(index.chunks):
        covered = i not in uncovered
        if covered and not need_defs:
            continue
        try:
            data = cache.decompress(i)
        except RecordingError as exc:
            index.warnings.append(f"{exc}; skipped")
            index.chunks_skipped.append(info.start)
            continue
        found: dict[int, list[tuple[int, int]]] = {}
        try:
            for op, body, off in _records_with_offsets(data):
                if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    _add_definition(index, op, body)
                elif op == Opcode.MESSAGE and not covered and len(body) >= _MSG_HEAD.size:
                    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(body)
                    found.setdefault(cid, []).append((log_time, off))
        except (ValueError, EndOfFile, UnicodeDecodeError, struct.error):
            index.warnings.append(
                f"{path}: malformed records inside the chunk at offset {info.start}; skipped"
            )
            index.chunks_skipped.append(info.start)
            continue
        for cid, rows in found.items():
            per_channel.setdefault(cid, []).append((np.array(rows, dtype=np.uint64), i))
        need_defs = {cid for cid in per_channel if cid not in index.channels}
    for cid, rows in unchunked.items():
        per_channel.setdefault(cid, []).append((np.array(rows, dtype=np.uint64), UNCHUNKED))
    for cid, parts in per_channel.items():
        if cid in index.channels:
            index.messages[cid] = _merge(parts)


def _add_definition(index: McapIndex, op: int, body: bytes | memoryview) -> None:
    if op == Opcode.SCHEMA:
        s = _parse(Schema, body)
        index.schemas.setdefault(s.id, s)
    elif op == Opcode.CHANNEL:
        c = _parse(Channel, body)
        index.channels.setdefault(c.id, c)
    else:
        m = _parse(Metadata, body)
        index.metadata[m.name] = m.metadata


def _records_with_offsets(buf: bytes):
    view = memoryview(buf)
    pos, n = 0, len(view)
    while pos < n:
        if pos + _REC_HEAD.size > n:
            raise ValueError(f"record header cut at {pos}")
        op, length = _REC_HEAD.unpack_from(view, pos)
        start = pos + _REC_HEAD.size
        if start + length > n:
            raise ValueError(f"record at {pos} runs past the end")
        yield op, view[start : start + length], pos
        pos = start + length


def _fill_chunk_header(info: ChunkInfo, body: bytes) -> None:
    start, end, usize, _crc = _CHUNK_HEAD.unpack_from(body)
    (clen,) = struct.unpack_from("<I", body, _CHUNK_HEAD.size)
    if clen > 64:
        raise ValueError("compression name too long")
    info.compression = bytes(body[_CHUNK_HEAD.size + 4 : _CHUNK_HEAD.size + 4 + clen]).decode()
    info.uncompressed_size, info.start_ns, info.end_ns = usize, start, end


# ---------------------------------------------------------------------------------------------
# Reading chunks and messages
# ---------------------------------------------------------------------------------------------
_tls = threading.local()


def _zstd() -> zstandard.ZstdDecompressor:
    d = getattr(_tls, "zstd", None)
    if d is None:
        d = _tls.zstd = zstandard.ZstdDecompressor()
    return d


class ChunkCache:
    """Decompressed chunks of one index, CRC-checked, least recently used first out.

    Thread-safe: two threads asking for the same chunk wait for one decompression.
    A chunk that failed once fails again at once (its error is kept).
    """

    def __init__(self, index: McapIndex, fd: int, max_bytes: int = 96 * 1024 * 1024) -> None:
        self.index, self.fd, self.max_bytes = index, fd, max_bytes
        self._lru: OrderedDict[int, bytes] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._inflight: dict[int, threading.Event] = {}
        self._failed: dict[int, ChunkError] = {}

    def get(self, i: int) -> bytes:
        while True:
            with self._lock:
                data = self._lru.get(i)
                if data is not None:
                    self._lru.move_to_end(i)
                    return data
                if i in self._failed:
                    raise self._failed[i]
                ev = self._inflight.get(i)
                if ev is None:
                    ev = self._inflight[i] = threading.Event()
                    break
            ev.wait()
        try:
            data = self.decompress(i)
        except ChunkError as exc:
            with self._lock:
                self._failed[i] = exc
            raise
        finally:
            with self._lock:
                self._inflight.pop(i, None)
            ev.set()
        with self._lock:
            self._lru[i] = data
            self._bytes += len(data)
            while self._bytes > self.max_bytes and len(self._lru) > 2:
                _, old = self._lru.popitem(last=False)
                self._bytes -= len(old)
        return data

    def prefetch(self, i: int) -> None:
        """Decompress chunk ``i`` into the cache; a damaged chunk is only remembered."""
        try:
            self.get(i)
        except ChunkError:
            pass

    @property
    def failed(self) -> dict[int, ChunkError]:
        return dict(self._failed)

    def decompress(self, i: int) -> bytes:
        """Read, decompress and CRC-check chunk ``i`` (no caching)."""
        info = self.index.chunks[i]

        def fail(problem: str) -> ChunkError:
            return ChunkError(self.index.path, info.start, problem)

        raw = os.pread(self.fd, info.length, info.start)
        if len(raw) != info.length:
            raise fail("is cut short by the end of the file")
        try:
            op, length = _REC_HEAD.unpack_from(raw)
            if op != Opcode.CHUNK or length + _REC_HEAD.size != info.length:
                raise ValueError("not a chunk record")
            start, end, usize, crc = _CHUNK_HEAD.unpack_from(raw, _REC_HEAD.size)
            pos = _REC_HEAD.size + _CHUNK_HEAD.size
            (clen,) = struct.unpack_from("<I", raw, pos)
            compression = raw[pos + 4 : pos + 4 + clen].decode()
            pos += 4 + clen
            (dlen,) = struct.unpack_from("<Q", raw, pos)
            pos += 8
            if pos + dlen != len(raw):
                raise ValueError("chunk payload length does not match the record")
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise fail(f"is malformed ({exc})") from None
        payload = memoryview(raw)[pos:]
        try:
            if compression == "zstd":
                data = _zstd().decompress(payload, max_output_size=usize)
            elif compression == "lz4":
                data = lz4.frame.decompress(payload)
            elif compression == "":
                data = bytes(payload)
            else:
                raise fail(f"uses unsupported compression {compression!r}")
        except ChunkError:
            raise
        except Exception as exc:  # noqa: BLE001 - zstd and lz4 raise their own error types
            why = " ".join(str(exc).split())
            raise fail(f"is corrupt: {compression} decompression failed ({why})") from None
        if len(data) != usize:
            raise fail(f"is corrupt: {len(data)} bytes decompressed, {usize} expected")
        if crc != 0 and crc32(data) != crc:
            raise fail("is corrupt: CRC mismatch")
        return data

    def message(self, chunk: int, offset: int) -> tuple[int, int, memoryview]:
        """(channel id, log time, payload) of the message record at ``offset``."""
        if chunk == UNCHUNKED:
            raw = os.pread(self.fd, _REC_HEAD.size, offset)
            _, length = _REC_HEAD.unpack(raw)
            buf = memoryview(os.pread(self.fd, length, offset + _REC_HEAD.size))
            body = buf
        else:
            data = self.get(chunk)
            op = length = 0
            if offset + _REC_HEAD.size <= len(data):
                op, length = _REC_HEAD.unpack_from(data, offset)
            start = offset + _REC_HEAD.size
            if op != Opcode.MESSAGE or start + length > len(data):
                raise ChunkError(
                    self.index.path,
                    self.index.chunks[chunk].start,
                    f"has no message at offset {offset} (bad message index)",
                )
            body = memoryview(data)[start : start + length]
        if len(body) < _MSG_HEAD.size:
            raise RecordingError(f"{self.index.path}: message record at {offset} is too short")
        cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(body)
        return cid, log_time, body[_MSG_HEAD.size :]
