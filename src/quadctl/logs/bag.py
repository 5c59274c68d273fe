"""ROS 1 bags, written and read with the pure-Python ``rosbags`` package (``rosbags.rosbag1`` and its Noetic type
store); the topics are those of :mod:`quadctl.logs.topics`. A bag has no metadata records: the run's metadata
and the scenario TOML are the latched ``std_msgs/String`` topics ``/quadctl/meta`` and ``/quadctl/scenario``.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Reader, ReaderError, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from quadctl.errors import ConfigError
from quadctl.io import atomic_path
from quadctl.logs import _wire
from quadctl.logs.flight import Flight
from quadctl.logs.table import Parts
from quadctl.logs.topics import META_TOPIC, build_topics, interleaved, parts_from_messages, read_topics

__all__ = ["read", "write"]


def write(path: Path, fl: Flight) -> Path:
    """Write ``fl`` as a ROS 1 bag (LZ4 chunks) at ``path`` (atomically); returns the path."""
    topics, extra, _meta = build_topics(fl, ros_version=1)
    ts = _wire.typestore(1, extra)
    with atomic_path(path) as tmp:
        tmp.unlink()  # rosbags creates the file itself
        w = Writer(tmp)
        w.set_compression(Writer.CompressionFormat.LZ4)
        with w:
            conns = []
            for t in topics:  # the definitions with quadctl_msgs' unit comments, and their canonical MD5s
                text, md5 = _wire.msgdef(ts, t.msgtype, 1, extra)
                latching = 1 if t.latched else None
                conns.append(
                    w.add_connection(t.name, t.msgtype, msgdef=text, md5sum=md5, callerid="/quadctl", latching=latching)
                )
            rows = [_wire.serialize(ts, t.msgtype, t.value, t.n, ros_version=1) for t in topics]
            for conn, t, data in zip(conns, topics, rows, strict=True):
                if t.latched:
                    w.write(conn, int(t.times[0]), data[0])
            for i, k in interleaved(topics):  # in time order
                w.write(conns[i], int(topics[i].times[k]), rows[i][k])
    return path


def read(path: Path) -> Parts:
    """The result's parts (:data:`~quadctl.logs.table.Parts`) of a bag written by :func:`write`, deserialised
    with ``rosbags``, the types taken from the bag's own message definitions."""
    msgs: dict[str, list[Any]] = defaultdict(list)
    meta: dict[str, Any] | None = None
    try:
        with Reader(path) as reader:
            ts = get_typestore(Stores.ROS1_NOETIC)
            types: dict[str, Any] = {}
            for conn in reader.connections:
                types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            ts.register(types)
            meta_conns = [c for c in reader.connections if c.topic == META_TOPIC]
            for c, _t, raw in reader.messages(connections=meta_conns) if meta_conns else ():
                meta = json.loads(ts.deserialize_ros1(raw, c.msgtype).data)
            if meta is not None:
                wanted = [c for c in reader.connections if c.topic in read_topics(meta)]
                for conn, _t, raw in reader.messages(connections=wanted):
                    msgs[conn.topic].append(ts.deserialize_ros1(raw, conn.msgtype))
    except ReaderError as exc:
        raise ConfigError("log file", str(path), f"is not a readable ROS 1 bag ({exc})") from None
    if meta is None:
        raise ConfigError("log file", str(path), f"is not a quadctl flight log (no {META_TOPIC} topic)")
    return parts_from_messages(str(path), meta, msgs)
