"""A run's MCAP file: the channels, their schemas, the run's metadata, written in flushed chunks and read back.

MCAP is ROS 2's default recording format; Foxglove, PlotJuggler, ``ros2 bag`` and the ``mcap`` package read it.
One file per run folder, ``run.mcap``, holds:

=============== ================================ ======================================================
topic           schema (``ros2msg``, CDR)        rows
=============== ================================ ======================================================
/records        flexrt_msgs/msg/CycleRecord      the controller's per-cycle records (every cycle;
                                                 :mod:`flexrt.master.records`)
/plant          flexrt_msgs/msg/PlantRow         the emulated drive's true plant, one row per SYNC
                                                 (:mod:`flexrt.recording.plant`)
/drive/events   flexrt_msgs/msg/PlantRow         the drive's rows between SYNCs: a state change, an
                                                 EMCY, a torque change of its own (fault reactions)
/can            flexrt_msgs/msg/CanFrame         every frame on the bus with the bus's time stamp
/tracking       flexrt_msgs/msg/Tracking         per control sample: t = k T, the reference r, the link
                                                 angle y, the tracking error e = r - y (the recorder
                                                 computes r from the config, as the bench report does)
/sim/<law>      flexrt_msgs/msg/SimSample        ``flexrt sim``: each controller's simulated samples
                                                 (log time: the sample's t from 0)
=============== ================================ ======================================================

Each schema names every field with its unit in a comment (:mod:`flexrt.recording.cdr`). Each channel's metadata
holds ``numpy_fields`` (the row's numpy layout) and ``stream_meta`` (its writer's header: period, node id, ...);
the file's metadata record ``flexrt`` the run's (flexrt version and commit, host, python-can and canopen versions)
and an attachment ``config.yaml`` the resolved configuration. Log times are Unix time [ns]: the monotonic stamps of
the processes are moved onto it with their stream's ``opened_monotonic`` / ``opened_unix`` pair.

:class:`RunWriter` writes zstd-compressed chunks, one per :meth:`RunWriter.flush`: every flush ends a chunk and
hands it to the kernel, so a recorder killed at any moment leaves a file whose chunks up to the last flush are
whole. :func:`read_run` reads a file back with the ``mcap`` package's streaming reader, which needs no summary:
a finished file and one cut by a SIGKILL alike (a torn last chunk is reported and ignored).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from flexrt.recording import cdr

FILE = "run.mcap"
PROFILE = "ros2"
TOPIC_RECORDS, TOPIC_PLANT, TOPIC_EVENTS, TOPIC_CAN = "/records", "/plant", "/drive/events", "/can"
TOPIC_TRACKING = "/tracking"
SCHEMAS = {TOPIC_RECORDS: "flexrt_msgs/msg/CycleRecord", TOPIC_PLANT: "flexrt_msgs/msg/PlantRow",
           TOPIC_EVENTS: "flexrt_msgs/msg/PlantRow", TOPIC_CAN: "flexrt_msgs/msg/CanFrame",
           TOPIC_TRACKING: "flexrt_msgs/msg/Tracking"}


@dataclass
class Channel:
    """A registered channel: its id, the rows' numpy dtype, messages written so far."""

    id: int
    dtype: np.dtype
    count: int = 0


class RunWriter:
    """``run.mcap`` being written; ``OSError`` from the file propagates (the recorder decides)."""

    def __init__(self, path: str | Path, metadata: dict[str, str], config_text: str | None) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._writer = Writer(self._file, chunk_size=1 << 24, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="flexrt")
        self._writer.add_metadata("flexrt", metadata)
        if config_text is not None:
            now = time.time_ns()
            self._writer.add_attachment(now, now, "config.yaml", "application/yaml", config_text.encode())
        self.channels: dict[str, Channel] = {}
        self._schemas: dict[str, int] = {}
        self.closed = False
        self._writer.flush()

    def channel(self, topic: str, dtype: np.dtype, docs: dict[str, str], meta: dict[str, Any],
                schema_name: str | None = None) -> Channel:
        """The channel of ``topic`` (registered at its first use, with its schema and metadata); ``schema_name``
        for a topic not in :data:`SCHEMAS`."""
        ch = self.channels.get(topic)
        if ch is None:
            name = schema_name or SCHEMAS[topic]
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._schemas[name] = self._writer.register_schema(name, "ros2msg",
                                                                         cdr.schema(dtype, docs).encode())
            cid = self._writer.register_channel(topic, "cdr", sid, {
                "numpy_fields": json.dumps(cdr.fields_json(dtype)),
                "stream_meta": json.dumps({k: v for k, v in meta.items() if k != "schema"}, default=str)})
            ch = self.channels[topic] = Channel(cid, dtype)
        return ch

    def write(self, channel: Channel, rows: np.ndarray, log_ns: np.ndarray) -> None:
        """``rows`` as messages, logged at ``log_ns`` [ns, Unix]."""
        add = self._writer.add_message
        seq = channel.count
        for data, t in zip(cdr.encode(rows), log_ns.tolist(), strict=True):
            add(channel.id, t, data, t, seq)
            seq += 1
        channel.count = seq

    def flush(self) -> None:
        """End the chunk in progress and hand the file's bytes to the kernel."""
        self._writer.flush()

    def close(self) -> None:
        """The summary and footer (a finished file); idempotent."""
        if not self.closed:
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()


@dataclass
class RunFile:
    """A run's MCAP as read: per topic the rows, its ``stream_meta``; the ``flexrt`` metadata; the attachments."""

    path: Path
    rows: dict[str, np.ndarray] = field(default_factory=dict)
    log_ns: dict[str, np.ndarray] = field(default_factory=dict)
    channel_meta: dict[str, dict[str, Any]] = field(default_factory=dict)
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)  # topic: (schema name, its .msg text)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    finished: bool = False  # it had its footer (the recorder closed it)
    torn: str | None = None  # what ended the reading of a cut file


def read_run(path: str | Path) -> RunFile:
    """Read ``path`` (``OSError`` if it cannot be opened); a cut file gives what its whole chunks hold."""
    from mcap import records as r
    from mcap.stream_reader import StreamReader

    out = RunFile(Path(path))
    topics: dict[int, str] = {}
    schemas: dict[int, tuple[str, str]] = {}
    dtypes: dict[int, np.dtype] = {}
    payloads: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, r.Schema):
                    schemas[rec.id] = (rec.name, rec.data.decode())
                elif isinstance(rec, r.Channel):
                    topics[rec.id] = rec.topic
                    if rec.schema_id in schemas:
                        out.schemas[rec.topic] = schemas[rec.schema_id]
                    dtypes[rec.id] = cdr.dtype_from(json.loads(rec.metadata["numpy_fields"]))
                    out.channel_meta[rec.topic] = json.loads(rec.metadata.get("stream_meta", "{}"))
                    payloads.setdefault(rec.id, [])
                    times.setdefault(rec.id, [])
                elif isinstance(rec, r.Message) and rec.channel_id in dtypes:
                    payloads[rec.channel_id].append(rec.data)
                    times[rec.channel_id].append(rec.log_time)
                elif isinstance(rec, r.Metadata):
                    out.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, r.Attachment):
                    out.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, r.Footer):
                    out.finished = True
        except Exception as e:  # noqa: BLE001 - a file cut inside a record: what came before it stands
            out.torn = f"{type(e).__name__}: {e}"
    for cid, topic in topics.items():
        out.rows[topic] = cdr.decode(payloads[cid], dtypes[cid])
        out.log_ns[topic] = np.asarray(times[cid], np.int64)
    return out
