"""Reading an MCAP file record by record: ``scan``, one checked pass over a whole file.

It stops at the first record that the file does not hold entirely, so a truncated log (a
killed writer) gives back every complete chunk, and it tells a file that ends early from a
damaged one: a CRC mismatch (chunk, attachment, data section, summary), a chunk that does not
decompress, a record that cannot be parsed or overruns its chunk, bytes after the footer, or
records that do not chain up to a footer raise ``LogCorruptError``, never another exception.

Why not ``mcap``'s own readers (mcap 1.6):
``SeekingReader`` (``make_reader`` on a file) needs the footer and summary, so it cannot read a
truncated log at all, and it does not check the data-section CRC. ``StreamReader`` reads a
truncated log but says so only through whatever the cut record raises (``EndOfFile``,
``struct.error``, ``ZstdError``...), the same exceptions as damage, and with no position; it
skips the attachment CRC and ignores the summary CRC and any bytes after the footer. A reader
built on it that keeps this module's guarantees (a file object that records short reads,
plus the attachment, summary, trailing-bytes and footer checks here) passes the truncation and
bit-flip tests of ``tests/test_log.py``, but ``read`` is then much slower (``StreamReader``
builds a ``Message`` object per message, and ``SeekingReader.iter_messages`` is slower still;
``benchmarks/bench_logging.py`` times ``read`` against a ``StreamReader`` pass over the same
file), and on damaged files read without CRCs it took 6 of 3000 single-bit flips for a
truncation and crashed on 4 (``OverflowError``). This pass slices the records out of the
buffer and leaves the payloads to one numpy decode per channel.
"""

from __future__ import annotations

import dataclasses
import io
import struct
import zlib

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema

from ipmj.log.errors import LogCorruptError, LogFormatError
from ipmj.log.mcap_writer import MAGIC, MESSAGE_HEADER_SIZE

__all__ = ["Scan", "scan"]


@dataclasses.dataclass
class Scan:
    """What a pass over the file found."""

    size: int
    complete: bool = False  # the file ends with a footer and the closing magic
    detail: str = ""
    chunks: int = 0
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    attachments: list[Attachment] = dataclasses.field(default_factory=list)
    # channel id -> lists of sequence numbers, log times (ns), payloads
    messages: dict[int, tuple[list[int], list[int], list[memoryview]]] = dataclasses.field(default_factory=dict)


_NAMES = {int(op): op.name for op in Opcode}
#: The fewest bytes of the records read here by offset rather than parsed.
_MIN_LENGTH = {Opcode.MESSAGE: MESSAGE_HEADER_SIZE, Opcode.ATTACHMENT: 4, Opcode.DATA_END: 4}


#: A record claiming more is damage, not a record cut short: ipmj writes chunks of about
#: 100 KB (``DEFAULT_CHUNK_TICKS``) and a model of a few KB, and no log nears 1 TiB.
MAX_RECORD_BYTES = 1 << 40
#: Largest uncompressed/compressed size ratio of a zstd chunk that is believed before its
#: output is allocated (zstandard allocates the claimed size up front). ipmj's chunks measure
#: 10x to 29x (0 to 30 constant signals, zstd levels 1 to 22); 256x leaves room for wide
#: controllers while a crafted claim can make a read allocate at most 256 bytes per byte of file.
MAX_ZSTD_RATIO = 256


class _Overrun(Exception):
    def __init__(self, claimed: int, remaining: int) -> None:
        super().__init__(claimed, remaining)
        self.claimed, self.remaining = claimed, remaining


class _RecordBody(io.BytesIO):
    """A record's content for ``mcap``'s parsers, whose reads accept a short result: here a
    length that claims more than the record still holds is refused before anything is read."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self._size = len(data)

    def read(self, n: int | None = -1) -> bytes:
        if n is not None and n >= 0 and n > self._size - self.tell():
            raise _Overrun(n, self._size - self.tell())
        return super().read(n)


def _parse(cls, body: memoryview, where: str):
    """The record of class ``cls`` in ``body``, which the file holds entirely (``where``: its
    place, for the error). Before the data end no CRC covers a record outside the chunks, so
    damage can show first here."""
    try:
        return cls.read(ReadDataStream(_RecordBody(bytes(body))))
    except _Overrun as exc:
        raise LogCorruptError(f"{where}: a {cls.__name__} record claims a {exc.claimed}-byte field where it "
                              f"holds {exc.remaining} more bytes: the file is damaged") from None
    except (McapError, struct.error, ValueError, OverflowError) as exc:  # UnicodeDecodeError is a ValueError
        raise LogCorruptError(f"{where}: cannot parse a {cls.__name__} record ({exc!r}): the file is damaged") from None


def _decompress(chunk: Chunk, where: int) -> bytes:
    """A zstd chunk's content; its size claims are checked before zstandard allocates them."""
    claimed, packed = chunk.uncompressed_size, len(chunk.data)
    if claimed > MAX_ZSTD_RATIO * max(packed, 64):
        raise LogCorruptError(f"chunk at byte {where}: claims {claimed} bytes uncompressed from {packed} "
                              f"compressed (over {MAX_ZSTD_RATIO}x): the file is damaged")
    try:
        # zstandard allocates the size in the frame header, whatever max_output_size says
        in_frame = zstandard.frame_content_size(chunk.data)
        if in_frame not in (-1, claimed):
            raise LogCorruptError(f"chunk at byte {where}: its zstd frame claims {in_frame} bytes, the chunk "
                                  f"{claimed}: the file is damaged")
        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=claimed)
    except zstandard.ZstdError as exc:
        raise LogCorruptError(f"chunk at byte {where}: cannot decompress it ({exc})") from None


def _add_message(found: Scan, data: memoryview, start: int, end: int) -> None:
    channel_id, seq, log_time, _ = struct.unpack_from("<HIQQ", data, start)
    entry = found.messages.setdefault(channel_id, ([], [], []))
    entry[0].append(seq)
    entry[1].append(log_time)
    entry[2].append(data[start + MESSAGE_HEADER_SIZE:end])


def _scan_chunk(found: Scan, body: memoryview, where: int, check_crcs: bool) -> None:
    chunk = _parse(Chunk, body, f"chunk at byte {where}")
    if chunk.compression == "zstd":
        data = _decompress(chunk, where)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise LogFormatError(f"chunk at byte {where}: unsupported compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise LogCorruptError(f"chunk at byte {where}: {len(data)} bytes after decompression, "
                              f"{chunk.uncompressed_size} expected")
    if check_crcs and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogCorruptError(f"chunk at byte {where}: CRC mismatch (expected {chunk.uncompressed_crc:#010x}, "
                              f"computed {zlib.crc32(data):#010x}): the file is damaged")
    view = memoryview(data)
    pos, size = 0, len(data)
    while pos < size:
        if pos + 9 > size:
            raise LogCorruptError(f"chunk at byte {where}: a record overruns the chunk")
        op, length = struct.unpack_from("<BQ", view, pos)
        start, end = pos + 9, pos + 9 + length
        if end > size:
            raise LogCorruptError(f"chunk at byte {where}: a record overruns the chunk")
        if op == Opcode.MESSAGE:
            if length < MESSAGE_HEADER_SIZE:
                raise LogCorruptError(f"chunk at byte {where}: a message record is too short")
            _add_message(found, view, start, end)
        elif op == Opcode.SCHEMA:
            s = _parse(Schema, view[start:end], f"chunk at byte {where}")
            found.schemas.setdefault(s.id, s)
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, view[start:end], f"chunk at byte {where}")
            found.channels.setdefault(c.id, c)
        pos = end
    found.chunks += 1


def scan(buf: bytes, check_crcs: bool) -> Scan:
    """One pass over the records; stops at the first one that the file does not hold entirely."""
    size = len(buf)
    found = Scan(size=size)
    if size < 8 and MAGIC.startswith(buf):
        found.detail = f"the file ends inside the opening magic ({size} bytes)"
        return found
    if buf[:8] != MAGIC:
        raise LogFormatError("not an MCAP file (it does not start with the MCAP magic)")
    view = memoryview(buf)
    pos = 8
    while True:
        if pos == size:
            found.detail = f"the file ends after {size} bytes, at a record boundary, before the footer"
            break
        if pos + 9 > size:
            found.detail = f"the file ends inside a record header at byte {pos} of {size}"
            break
        op, length = struct.unpack_from("<BQ", view, pos)
        start, end = pos + 9, pos + 9 + length
        name = _NAMES.get(op, f"opcode {op:#04x}")
        if length > MAX_RECORD_BYTES:
            raise LogCorruptError(f"a {name} record at byte {pos} claims {length} bytes (over 2**40): "
                                  "the file is damaged")
        if length < _MIN_LENGTH.get(op, 0):
            raise LogCorruptError(f"a {name} record at byte {pos} is {length} bytes, too short: the file is damaged")
        if end > size:
            found.detail = f"the file ends inside a {name} record (bytes {pos}..{end}) after {size} bytes"
            break
        body = view[start:end]
        if op == Opcode.CHUNK:
            _scan_chunk(found, body, pos, check_crcs)
        elif op == Opcode.MESSAGE:
            _add_message(found, view, start, end)
        elif op == Opcode.SCHEMA:
            s = _parse(Schema, body, f"record at byte {pos}")
            found.schemas.setdefault(s.id, s)  # the summary repeats them
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, body, f"record at byte {pos}")
            found.channels.setdefault(c.id, c)
        elif op == Opcode.METADATA:
            m = _parse(Metadata, body, f"record at byte {pos}")
            found.metadata[m.name] = m.metadata
        elif op == Opcode.ATTACHMENT:
            if check_crcs:
                (crc,) = struct.unpack_from("<I", body, length - 4)
                if crc != 0 and crc != zlib.crc32(body[:-4]):
                    raise LogCorruptError(f"attachment at byte {pos}: CRC mismatch: the file is damaged")
            found.attachments.append(_parse(Attachment, body, f"record at byte {pos}"))
        elif op == Opcode.DATA_END:
            (crc,) = struct.unpack_from("<I", body, 0)
            if check_crcs and crc != 0 and crc != zlib.crc32(view[:pos]):
                raise LogCorruptError(f"data section CRC mismatch (expected {crc:#010x}): the file is damaged")
        elif op == Opcode.FOOTER:
            footer = _parse(Footer, body, f"record at byte {pos}")
            if check_crcs and footer.summary_crc != 0:
                head = footer.summary_start or pos
                if zlib.crc32(view[head:end - 4]) != footer.summary_crc:
                    raise LogCorruptError("summary CRC mismatch: the file is damaged")
            if buf[end:] == MAGIC:
                found.complete = True
            elif MAGIC.startswith(buf[end:]):
                found.detail = "the file ends inside the closing magic"
            else:
                raise LogCorruptError(f"{size - end} unexpected bytes after the footer")
            break
        pos = end
    if not found.complete:
        # A writer that was killed never wrote a footer; a file that has one but whose records
        # do not chain up to it is damaged, not truncated.
        if size >= 8 + 37 and buf[-8:] == MAGIC and buf[-37] == Opcode.FOOTER \
                and buf[-36:-28] == struct.pack("<Q", 20):
            raise LogCorruptError(f"records do not chain up to the footer ({found.detail}): the file is damaged")
    return found
