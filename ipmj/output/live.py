"""Live viewing: a run's log served to Foxglove over its WebSocket protocol, paced in real time.

``ipmj run --live`` simulates the run (the engine runs far faster than real time),
writes its MCAP log as always, then serves that log's messages, with the same channels,
schemas and payloads, through the Foxglove SDK's WebSocket server on localhost, paced to
``speed`` times real time by their log times (the simulated time). Foxglove's "Open
connection" (Foxglove WebSocket, ``ws://127.0.0.1:PORT``) shows the cart-pole move in the 3D
panel and the plots grow. Serving starts once a client subscribes to a channel (it waits up to
``wait`` s for one), so the run is seen from its start.

What is served is what was logged: the run's results never depend on a viewer. A port in use,
a client that disconnects, no client at all: each is one line (``LiveError`` or a note).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["LiveError", "LiveServer", "DEFAULT_PORT", "DEFAULT_WAIT", "SUBPROTOCOL"]

#: Foxglove's default WebSocket port.
DEFAULT_PORT = 8765
#: Seconds to wait for a client before giving up (the log is written either way).
DEFAULT_WAIT = 120.0
#: The WebSocket subprotocol of Foxglove's live protocol (what a client asks for).
SUBPROTOCOL = "foxglove.sdk.v1"
#: Messages published ahead of the pace at most, s of wall time: the loop sleeps in steps.
_SLACK = 0.005
#: After the first subscription, how long the other subscriptions of that client get to arrive.
_SETTLE = 0.3


class LiveError(RuntimeError):
    """Live viewing cannot start (the port is in use, the SDK is missing): one line."""


class _Listener:
    """Counts subscribing clients and says, once each, when one leaves."""

    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.subscribed = threading.Event()
        self._lock = threading.Lock()
        self._channels: dict[int, set[int]] = {}

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            new = client.id not in self._channels
            self._channels.setdefault(client.id, set()).add(channel.id)
        if new:
            self.say(f"live: client {client.id} connected")
        self.subscribed.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            held = self._channels.get(client.id)
            if held is None:
                return
            held.discard(channel.id)
            gone = not held
            if gone:
                del self._channels[client.id]
        if gone:
            self.say(f"live: client {client.id} left; the run goes on")

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._channels)


class LiveServer:
    """A Foxglove WebSocket server on ``host:port`` (``port`` 0: any free port; ``port``
    attribute: the one bound). Start it before the run, so that a port in use is said before
    anything runs; then ``serve(log_path)``; ``close()`` (or ``with``) stops it.

    Raises ``LiveError`` if the server cannot start.
    """

    def __init__(self, *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 say: Callable[[str], None] = print) -> None:
        try:
            import foxglove
        except ImportError:
            raise LiveError("live viewing needs the Foxglove SDK: pip install 'ipmj[live]'") from None
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise LiveError(f"port must be an integer from 0 to 65535, got {port!r}")
        self._foxglove = foxglove
        self.say = say
        self.listener = _Listener(say)
        self._context = foxglove.Context()  # channels of this server alone, not the process's
        try:
            self._server = foxglove.start_server(name="ipmj", host=host, port=port, server_listener=self.listener,
                                                 context=self._context)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveError(f"cannot serve on {host}:{port}: {_reason(exc)}") from None
        self.host = host
        self.port = int(self._server.port)
        self.url = f"ws://{host}:{self.port}"

    def serve(self, log_path: str | os.PathLike, *, speed: float = 1.0, wait: float = DEFAULT_WAIT) -> dict[str, Any]:
        """Serve the log at ``log_path`` paced to ``speed`` times real time, once a client
        subscribes (waiting up to ``wait`` s). Returns ``{"served": bool, "messages", "wall_s",
        "clients"}`` (``served`` False if no client came)."""
        from mcap.reader import make_reader

        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive finite multiple of real time, got {speed!r}")
        fg = self._foxglove
        with open(log_path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            channels = {}
            for cid, ch in sorted(summary.channels.items()):
                s = summary.schemas.get(ch.schema_id)
                schema = fg.Schema(name=s.name, encoding=s.encoding, data=bytes(s.data)) if s is not None else None
                channels[cid] = fg.Channel(ch.topic, message_encoding=ch.message_encoding, schema=schema,
                                           metadata=dict(ch.metadata), context=self._context)
            self.say(f"live: {self.url}: in Foxglove, Open connection, Foxglove WebSocket, this URL "
                     f"(waiting up to {wait:g} s for a client)")
            if not self.listener.subscribed.wait(wait):
                self.say(f"live: no client connected in {wait:g} s; the run's log is {log_path}")
                return {"served": False, "messages": 0, "wall_s": 0.0, "clients": 0}
            time.sleep(_SETTLE)
            t0 = time.perf_counter()
            first: int | None = None
            n = 0
            for _, channel, message in reader.iter_messages(log_time_order=True):
                if first is None:
                    first = message.log_time
                due = (message.log_time - first) * 1e-9 / speed
                ahead = due - (time.perf_counter() - t0)
                if ahead > _SLACK:
                    time.sleep(ahead)
                channels[channel.id].log(message.data, log_time=message.log_time)
                n += 1
        wall = time.perf_counter() - t0
        self.say(f"live: served {n} messages in {wall:.1f} s ({speed:g} times real time)")
        return {"served": True, "messages": n, "wall_s": wall, "clients": self.listener.clients}

    def close(self) -> None:
        """Stop the server (idempotent)."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            server.stop()

    def __enter__(self) -> "LiveServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if "in use" in text.lower():
        return f"the port is in use ({text})" if text else "the port is in use"
    return text or type(exc).__name__
