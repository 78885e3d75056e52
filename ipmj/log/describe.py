"""``info``: what a run log holds, for ``ipmj log``; a truncated log is described, not refused."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from ipmj.log.errors import LogCorruptError
from ipmj.log.reader import channel_by_topic, end_event, incomplete_detail, read_log_bytes
from ipmj.log.scanner import scan
from ipmj.log.schemas import TOPIC_STATE

__all__ = ["info", "LogInfo", "ChannelInfo"]


@dataclasses.dataclass(frozen=True)
class ChannelInfo:
    """A channel of a log: topic, schema name, message encoding, number of messages read."""

    topic: str
    schema: str
    encoding: str
    messages: int


@dataclasses.dataclass(frozen=True)
class LogInfo:
    """What ``ipmj log`` prints.

    Attributes:
        path, size_bytes: the file.
        complete: the file is finished and the run's end is recorded.
        detail: why not, if not.
        chunks: complete chunks read.
        channels: every channel, with the messages read from complete chunks.
        first_time, last_time: log times of the first and last message, s (None if none).
        metadata: metadata records, name -> {key: text}.
        attachments: (name, media type, bytes) of each attachment.
        status, reason, end_time: the run's end (None/""/None if not recorded).
        samples: complete ticks.
    """

    path: Path
    size_bytes: int
    complete: bool
    detail: str
    chunks: int
    channels: tuple[ChannelInfo, ...]
    first_time: float | None
    last_time: float | None
    metadata: dict[str, dict[str, str]]
    attachments: tuple[tuple[str, str, int], ...]
    status: str | None
    reason: str
    end_time: float | None
    samples: int


def info(path: str | os.PathLike, *, check_crcs: bool = True) -> LogInfo:
    """Summary of the log at ``path``; a truncated log is described (``complete`` False),
    not refused. Raises ``LogCorruptError``/``LogFormatError`` like ``read``."""
    found = scan(read_log_bytes(path), check_crcs)
    end = end_event(found)
    channels = []
    times: list[int] = []
    for cid, ch in sorted(found.channels.items()):
        _, lts, _ = found.messages.get(cid, ([], [], []))
        if lts:
            times += [min(lts), max(lts)]
        schema = found.schemas.get(ch.schema_id)
        channels.append(ChannelInfo(ch.topic, schema.name if schema else "", ch.message_encoding, len(lts)))
    sid = channel_by_topic(found, TOPIC_STATE)
    samples = len(found.messages.get(sid, ([], [], []))[0]) if sid is not None else 0
    detail = incomplete_detail(found, end)
    try:
        status, reason, end_time = (str(end["status"]), str(end.get("reason", "")), float(end["time"])) \
            if end else (None, "", None)
    except (KeyError, TypeError, ValueError) as exc:
        raise LogCorruptError(f"{path}: malformed end status ({exc!r})") from None
    return LogInfo(
        path=Path(path), size_bytes=found.size, complete=not detail, detail=detail, chunks=found.chunks,
        channels=tuple(channels),
        first_time=min(times) / 1e9 if times else None, last_time=max(times) / 1e9 if times else None,
        metadata=found.metadata,
        attachments=tuple((a.name, a.media_type, len(a.data)) for a in found.attachments),
        status=status, reason=reason, end_time=end_time, samples=samples,
    )
