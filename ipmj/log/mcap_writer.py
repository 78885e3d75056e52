"""The MCAP chunk writer: records serialised with the ``mcap`` package's record classes, chunks
assembled here.

``mcap.writer.Writer.add_message`` is one Python call per message, and a tick's three channels
written that way cost more than the logging's per-tick budget; here the message records of a
whole chunk of ticks are one packed numpy record array (``tick_records``), so writing costs a
small part of it, mostly zstd (``benchmarks/bench_logging.py`` states the budget and measures
the write). ``mcap``'s own readers read the files
(``tests/test_log.py`` checks it, CRCs included).
"""

from __future__ import annotations

import functools
import struct
import zlib
from collections.abc import Sequence
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from ipmj.log.schemas import ipmj_version
from ipmj.log.schemas import field_tag, payload_dtype

__all__ = ["MAGIC", "MESSAGE_HEADER_SIZE", "McapWriter", "record_bytes", "message_record", "tick_dtype",
           "tick_records"]

MAGIC = b"\x89MCAP0\r\n"
#: Bytes of a message record's fields before its data: channel id, sequence, log time, publish time.
MESSAGE_HEADER_SIZE = 2 + 4 + 8 + 8


def record_bytes(record: McapRecord) -> bytes:
    """One record as it is written: opcode, length, content."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")


def message_record(channel_id: int, sequence: int, log_time: int, data: bytes) -> bytes:
    """A Message record (publish time = log time), packed directly: the same bytes as
    ``record_bytes(Message(...))`` (``tests/test_log.py``) at a fraction of its cost."""
    return _MESSAGE_HEAD.pack(Opcode.MESSAGE, MESSAGE_HEADER_SIZE + len(data), channel_id, sequence, log_time,
                              log_time) + data


@functools.lru_cache(maxsize=None)
def tick_dtype(widths: tuple[int, ...]) -> np.dtype:
    """One packed record per tick: for each per-tick channel, an MCAP message record
    (opcode, length, channel, sequence, log time, publish time) followed by its protobuf
    payload (``payload_dtype``)."""
    fields: list[tuple] = []
    for c, k in enumerate(widths):
        fields += [(f"op{c}", "u1"), (f"len{c}", "<u8"), (f"ch{c}", "<u2"), (f"seq{c}", "<u4"),
                   (f"lt{c}", "<u8"), (f"pt{c}", "<u8"), (f"p{c}", payload_dtype(k)[0])]
    return np.dtype(fields)  # packed: numpy does not align unless asked


def tick_records(
    channel_ids: Sequence[int],
    values: Sequence[np.ndarray],
    first_sequence: int,
    start: int,
) -> tuple[bytes, dict[int, tuple[np.ndarray, np.ndarray]]]:
    """The message records of n ticks, tick by tick (one message per channel per tick).

    Args:
        channel_ids: the per-tick channels, C of them.
        values: per channel, its (n, width) doubles; column 0 of ``values[0]`` is the tick's
            time in s (log time = publish time = its ns).
        first_sequence: sequence number of the first tick (taken modulo 2**32).
        start: offset of the first record inside the chunk, bytes.

    Returns:
        The records, and channel id -> (log times (n,) int64 ns, offsets (n,) int64 of each
        record inside the chunk): the chunk's message index.
    """
    widths = tuple(v.shape[1] for v in values)
    dtype = tick_dtype(widths)
    n = len(values[0])
    ticks = np.empty(n, dtype=dtype)
    ns = np.rint(values[0][:, 0] * 1e9).astype(np.int64)
    seq = np.arange(first_sequence, first_sequence + n, dtype=np.int64) & 0xFFFFFFFF
    index: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    offset_in_tick = 0
    for c, (channel_id, width, v) in enumerate(zip(channel_ids, widths, values)):
        pdtype, _ = payload_dtype(width)
        ticks[f"op{c}"] = Opcode.MESSAGE
        ticks[f"len{c}"] = MESSAGE_HEADER_SIZE + pdtype.itemsize
        ticks[f"ch{c}"] = channel_id
        ticks[f"seq{c}"] = seq
        ticks[f"lt{c}"] = ns
        ticks[f"pt{c}"] = ns
        payload = ticks[f"p{c}"]
        template = np.zeros(1, dtype=pdtype)
        for i in range(1, width + 1):
            template[f"g{i}"] = np.frombuffer(field_tag(i), dtype=np.uint8)
        payload[...] = template[0]
        for i in range(width):
            payload[f"v{i + 1}"] = v[:, i]
        index[channel_id] = (ns, start + offset_in_tick + np.arange(n, dtype=np.int64) * dtype.itemsize)
        offset_in_tick += 9 + MESSAGE_HEADER_SIZE + pdtype.itemsize
    return ticks.tobytes(), index


class McapWriter:
    """A minimal MCAP writer: header, schemas, channels, metadata and attachments outside
    chunks at the start, then pre-assembled chunks of messages, then the summary.

    Keeps the data-section CRC, the statistics and every index for the summary.
    """

    def __init__(self, stream: IO[bytes], *, compression_level: int) -> None:
        self._f = stream
        self._pos = 0
        self._crc = 0
        self._zstd = zstandard.ZstdCompressor(level=compression_level)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._messages = 0
        self._t_start: int | None = None
        self._t_end = 0
        self._n_attachments = 0
        self._n_metadata = 0

    def _emit(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def start(self) -> None:
        self._emit(MAGIC)
        self._emit(record_bytes(Header(profile="", library=f"ipmj {ipmj_version()}")))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._emit(record_bytes(schema))
        return schema.id

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=metadata)
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._emit(record_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        record = record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(record), name=name))
        self._n_metadata += 1
        self._emit(record)

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        # Times 0: simulated time has no meaning for it, and wall-clock time would make two
        # logs of the same run differ.
        att = Attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=data)
        record = record_bytes(att)
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._pos, length=len(record), log_time=0, create_time=0, data_size=len(data),
            name=name, media_type=media_type))
        self._n_attachments += 1
        self._emit(record)

    def add_chunk(self, records: bytes, index: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Write one chunk of message records and its message indexes.

        Args:
            records: the chunk's uncompressed content (message records only).
            index: channel id -> (log times (m,) int64 ns, offsets (m,) int64 of each message
                record inside ``records``), in increasing log time.
        """
        t0 = min(int(t[0]) for t, _ in index.values())
        t1 = max(int(t[-1]) for t, _ in index.values())
        compressed = self._zstd.compress(records)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=t0, message_end_time=t1,
                      uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records))
        chunk_bytes = record_bytes(chunk)
        chunk_start = self._pos
        self._emit(chunk_bytes)
        offsets: dict[int, int] = {}
        index_start = self._pos
        for channel_id, (times, where) in index.items():
            m = len(times)
            pairs = np.empty((m, 2), dtype="<u8")
            pairs[:, 0] = times
            pairs[:, 1] = where
            offsets[channel_id] = self._pos
            self._emit(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + 16 * m, channel_id, 16 * m))
            self._emit(pairs.tobytes())
            self._counts[channel_id] += m
            self._messages += m
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=chunk_start,
            chunk_length=len(chunk_bytes), message_index_offsets=offsets,
            message_index_length=self._pos - index_start, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(records)))
        self._t_start = t0 if self._t_start is None else min(self._t_start, t0)
        self._t_end = max(self._t_end, t1)

    def flush(self) -> None:
        self._f.flush()

    def finish(self) -> None:
        """Data end (with the data section's CRC), summary, footer, closing magic."""
        self._emit(record_bytes(DataEnd(data_section_crc=self._crc)))
        summary_start = self._pos
        builder = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: int, records: Sequence[McapRecord]) -> None:
            begin = builder.count
            for r in records:
                r.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=builder.count - begin))

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._messages, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=self._n_attachments,
            metadata_count=self._n_metadata, chunk_count=len(self._chunk_indexes),
            message_start_time=self._t_start or 0, message_end_time=self._t_end,
            channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + builder.count
        for g in groups:
            g.write(builder)
        summary = builder.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start)
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._f.write(summary)
        self._f.write(footer_head + struct.pack("<I", summary_crc) + MAGIC)
        self._f.flush()
