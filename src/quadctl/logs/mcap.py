"""MCAP flight logs with ROS 2 message schemas (``ros2msg`` / CDR), written with the ``mcap`` package and read
back with ``mcap.reader`` and ``mcap_ros2.decoder``; the topics are those of :mod:`quadctl.logs.topics`.

Besides the topics, two MCAP metadata records: ``quadctl`` (``json``: the run's metadata; and its main fields
as plain strings, for the metadata panels of Foxglove and ``mcap info``) and ``scenario`` (``toml``: the scenario
file as flown).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

import quadctl
from quadctl.errors import ConfigError
from quadctl.io import atomic_path
from quadctl.logs import _wire
from quadctl.logs.flight import Flight
from quadctl.logs.table import Parts
from quadctl.logs.topics import build_topics, interleaved, parts_from_messages, read_topics

__all__ = ["read", "write"]

#: QoS of a latched topic as rosbag2 writes it (durability 1 = transient local), so ``ros2 bag play`` latches it.
_LATCHED_QOS = """\
- history: 1
  depth: 1
  reliability: 1
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false
"""
#: The metadata fields also written as plain strings.
_SHOWN = ("scenario", "controller", "label", "seed", "status", "message", "quadctl_version", "control_dt", "imu")


def write(path: Path, fl: Flight) -> Path:
    """Write ``fl`` as an MCAP file at ``path`` (atomically); returns the path."""
    topics, extra, meta = build_topics(fl, ros_version=2)
    ts = _wire.typestore(2, extra)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library=f"quadctl {quadctl.__version__}")
        schemas: dict[str, int] = {}
        rows, chans = [], []
        for t in topics:
            if t.msgtype not in schemas:
                text, _ = _wire.msgdef(ts, t.msgtype, 2, extra)
                schemas[t.msgtype] = w.register_schema(name=t.msgtype, encoding="ros2msg", data=text.encode())
            chan_meta = {"offered_qos_profiles": _LATCHED_QOS} if t.latched else {}
            chans.append(w.register_channel(t.name, "cdr", schemas[t.msgtype], metadata=chan_meta))
            rows.append(_wire.serialize(ts, t.msgtype, t.value, t.n, ros_version=2))
        for i, t in sorted(enumerate(topics), key=lambda it: it[1].latched, reverse=True):  # latched ones first
            if t.latched:
                _add(w, chans[i], t.times, rows[i])
        for i, k in interleaved(topics):  # in time order
            ns = int(topics[i].times[k])
            w.add_message(chans[i], log_time=ns, data=rows[i][k], publish_time=ns, sequence=k)
        w.add_metadata("quadctl", {"json": json.dumps(meta, ensure_ascii=False), **{k: str(meta[k]) for k in _SHOWN}})
        w.add_metadata("scenario", {"name": str(meta["scenario"]), "toml": fl.scenario_toml})
        w.finish()
    return path


def _add(w: Writer, chan: int, times: np.ndarray, rows: list[bytes]) -> None:
    for k, data in enumerate(rows):
        w.add_message(chan, log_time=int(times[k]), data=data, publish_time=int(times[k]), sequence=k)


def read(path: Path) -> Parts:
    """The result's parts (:data:`~quadctl.logs.table.Parts`) of an MCAP log written by :func:`write`: the
    topics of :func:`~quadctl.logs.topics.read_topics`, decoded with ``mcap_ros2``'s decoder (~0.3 ms a message:
    a long log takes a while)."""
    meta: dict[str, Any] | None = None
    msgs: dict[str, list[Any]] = defaultdict(list)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for record in reader.iter_metadata():
                if record.name == "quadctl":
                    meta = json.loads(record.metadata["json"])
            if meta is None:
                raise ConfigError("log file", str(path), "is not a quadctl flight log (no 'quadctl' metadata record)")
            for _schema, channel, _message, decoded in reader.iter_decoded_messages(
                topics=read_topics(meta), log_time_order=False
            ):
                msgs[channel.topic].append(decoded)
    except (McapError, ValueError, KeyError) as exc:
        raise ConfigError("log file", str(path), f"is not a readable MCAP file ({exc})") from None
    return parts_from_messages(str(path), meta, msgs)
