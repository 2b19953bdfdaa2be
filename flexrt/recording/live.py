"""The live view: a run's channels served on 127.0.0.1 over Foxglove's WebSocket protocol (foxglove-sdk).

Foxglove (the app, or any client of the protocol) connects to ``ws://127.0.0.1:PORT`` and sees the channels of the
run's MCAP (:mod:`flexrt.recording.mcaprun`), with the same ``ros2msg`` schemas and CDR messages, the per-SYNC ones
decimated to :data:`LIVE_HZ` (a screen's rate): ``/records``, ``/tracking`` and ``/plant`` every
``rate / LIVE_HZ``-th row, a simulation's ``/sim/<controller>`` every ``rate / LIVE_HZ``-th sample (replayed),
``/drive/events`` whole; the bus's frames (``/can``, some 3000 a second) are in the file only. The server is
foxglove-sdk's, in the recorder's process: a slow client's queue is its own, bounded by the SDK, and a client that
connects or vanishes changes nothing upstream.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from flexrt.errors import FlexrtError
from flexrt.recording import cdr, mcaprun

LIVE_HZ = 200.0  # [Hz] the most a live channel carries
HOST = "127.0.0.1"
LINGER = 0.3  # [s] between the last rows and the server's stop
DEFAULT_PORT = 8765  # Foxglove's usual port
LIVE_TOPICS = (mcaprun.TOPIC_RECORDS, mcaprun.TOPIC_PLANT, mcaprun.TOPIC_EVENTS, mcaprun.TOPIC_TRACKING)
SIM_PREFIX = "/sim/"
_COUNTER = {mcaprun.TOPIC_RECORDS: "cycle", mcaprun.TOPIC_PLANT: "sync", mcaprun.TOPIC_TRACKING: "cycle"}


class LiveViewError(FlexrtError):
    """The live view cannot be served (its port is taken, ...)."""

    exit_code = 2


def decimation(period: float) -> int:
    """Every how many rows of a channel with a row per ``period`` [s] the live view sends one."""
    return max(1, round(1.0 / (period * LIVE_HZ)))


class LiveView:
    """foxglove-sdk's WebSocket server on ``HOST:port``; :meth:`publish` hands it rows of a channel."""

    def __init__(self, port: int, name: str = "flexrt") -> None:
        import foxglove

        self._foxglove = foxglove
        try:
            self.server = foxglove.start_server(name=name, host=HOST, port=port)
        except Exception as e:  # noqa: BLE001 - the SDK's error for a taken port is a RuntimeError of its own
            raise LiveViewError(f"cannot serve {HOST}:{port} ({e})") from e
        self.port = self.server.port
        self.channels: dict[str, Any] = {}
        self.sent: dict[str, int] = {}
        self.every: dict[str, int] = {}

    def channel(self, topic: str, dtype: np.dtype, docs: dict[str, str], schema: tuple[str, str] | None = None) -> Any:
        """The channel of ``topic``; ``schema``: (name, text) of a recorded one (default: made from dtype, docs)."""
        ch = self.channels.get(topic)
        if ch is None:
            fg = self._foxglove
            name, text = schema or (mcaprun.SCHEMAS[topic], cdr.schema(dtype, docs))
            ch = self.channels[topic] = fg.Channel(topic, message_encoding="cdr", schema=fg.Schema(
                name=name, encoding="ros2msg", data=text.encode()))
            self.sent[topic] = 0
        return ch

    def publish(self, topic: str, rows: np.ndarray, log_ns: np.ndarray, docs: dict[str, str],
                period: float | None = None, schema: tuple[str, str] | None = None) -> None:
        """The decimated part of ``rows`` (logged at ``log_ns`` [ns, Unix]) to the clients of ``topic``."""
        sim = topic.startswith(SIM_PREFIX)
        if not self.serves(topic) or not len(rows):
            return
        key = _COUNTER.get(topic)
        if key is not None or sim:
            every = self.every.setdefault(topic, decimation(period or 0.001))
            count = rows[key] if key is not None else np.round(rows["t"] / (period or 0.001)).astype(np.int64)
            keep = count % every == 0
            rows, log_ns = rows[keep], log_ns[keep]
        ch = self.channel(topic, rows.dtype, docs, schema)
        for data, t in zip(cdr.encode(rows), log_ns.tolist(), strict=True):
            ch.log(data, log_time=t)
        self.sent[topic] += len(rows)

    @staticmethod
    def serves(topic: str) -> bool:
        """Whether the live view carries ``topic``."""
        return topic in LIVE_TOPICS or topic.startswith(SIM_PREFIX)

    def close(self, linger: float = LINGER) -> None:
        """Stop serving, ``linger`` [s] after the last rows (the clients' queues drain)."""
        time.sleep(linger)
        self.server.stop()
