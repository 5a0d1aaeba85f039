"""rosbag2 bags with MCAP storage: writing (small chunks, flushed often) and reading (complete or cut short).

Format work is left to two maintained libraries:

- ``rosbags`` (0.11.x) builds the rosbag2 bag: the directory, the connections with their ROS 2 Jazzy
  message definitions (``ros2msg`` text from its Jazzy typestore) and RIHS01 type hashes, the QoS
  profiles, and ``metadata.yaml`` (version 9, the format of Jazzy's ``ros2 bag``) written at close.
- ``mcap`` (the reference Python library of the MCAP format) writes the MCAP file under it: rosbags'
  own MCAP writer keeps up to 1 MiB in memory with no way to flush it, so :class:`BagWriter` plugs a
  storage built on ``mcap.writer.Writer`` into rosbags' writer, whose ``flush()`` ends the current
  chunk and hands it to the operating system. A recorder killed with SIGKILL loses only what came
  after its last flush. ``mcap.stream_reader.StreamReader`` reads a file record by record, which is
  how :func:`read_bag` recovers a file that has no summary, footer or ``metadata.yaml``.

Bag layout (as ``ros2 bag record -s mcap -o DIR``)::

    DIR/metadata.yaml      written by close() only
    DIR/DIR_0.mcap         profile "ros2", schemas "ros2msg", messages CDR, zstd chunks

Times are integer nanoseconds: ``log_time`` is the recorder's receive time on its ROS clock (sim time
in a simulated run); the messages carry their own header stamps.
"""

from __future__ import annotations

import importlib
import os
import struct
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple, Optional, Union

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapStreamWriter
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

__all__ = [
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagWriter",
    "DEFAULT_CHUNK_SIZE",
    "bag_info",
    "message_class",
    "qos_from_rclpy",
    "read_bag",
    "read_messages",
    "recover_bag",
    "resolve_mcap",
]

#: Uncompressed bytes after which a chunk is closed even without a flush (a SIGKILL loses at most this).
DEFAULT_CHUNK_SIZE = 256 * 1024

PathLike = Union[str, os.PathLike]


class BagError(ValueError):
    """A path that is not a readable bag; the message is one line."""


# --------------------------------------------------------------------------- writing


class _FlushableMcapStorage:
    """rosbags storage plugin (its ``StorageWriter`` protocol) on top of ``mcap.writer.Writer``.

    Writes what rosbag2's own MCAP plugin writes: header profile ``ros2``, one schema per message type
    (encoding ``ros2msg``), one channel per connection (message encoding ``cdr``, metadata
    ``offered_qos_profiles`` and ``topic_type_hash``), and at close a ``rosbag2`` metadata record with
    the serialized bag metadata, then the summary (statistics, chunk and message indexes) and footer.
    """

    chunk_size = DEFAULT_CHUNK_SIZE

    def __init__(self, path: Path, compression) -> None:
        self.path = path / f"{path.name}_0.mcap"
        self._file = self.path.open("xb")
        self._mcap = McapStreamWriter(self._file, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile="ros2", library="octo_ros recorder (rosbags + mcap)")
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[int, int] = {}
        self.unflushed = 0  #: messages written since the last flush

    def add_msgtype(self, connection) -> None:
        fmt = "ros2idl" if connection.msgdef.format.name == "IDL" else "ros2msg"
        self._schema_ids[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, fmt, connection.msgdef.data.encode()
        )

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        metadata = {"offered_qos_profiles": offered_qos_profiles}
        if connection.digest:
            metadata["topic_type_hash"] = connection.digest
        self._channel_ids[connection.id] = self._mcap.register_channel(
            connection.topic,
            connection.ext.serialization_format,
            self._schema_ids[connection.msgtype],
            metadata,
        )

    def write(self, connection, timestamp: int, data, publish_time: Optional[int] = None) -> None:
        publish = int(timestamp) if publish_time is None else int(publish_time)
        self._mcap.add_message(self._channel_ids[connection.id], int(timestamp), bytes(data), publish)
        self.unflushed += 1

    def flush(self) -> None:
        """End the current chunk and pass everything to the operating system (no fsync)."""
        if hasattr(self._mcap, "flush"):  # mcap >= 1.6
            self._mcap.flush()
        else:  # older mcap: only the closed chunks (at most chunk_size bytes behind)
            self._file.flush()
        self.unflushed = 0

    def close(self, version: int, metadata: str) -> None:
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        if not self._file.closed:
            try:
                self._mcap.flush()
            finally:
                self._file.close()


class BagWriter(Rosbag2Writer):
    """A rosbags ``Writer`` for a rosbag2 version-9 bag with MCAP storage that can be flushed.

    Use as rosbags' writer: ``open()``, ``add_connection(topic, msgtype, typestore=..., msgdef=...,
    rihs01=..., offered_qos_profiles=[Qos...])``, ``write(connection, t_ns, cdr_bytes)``, then
    ``close()`` (summary, footer, ``metadata.yaml``). In between, :meth:`flush` makes everything
    written so far readable by :func:`read_bag` even if the process dies.

    :param path: the bag directory to create (it must not exist).
    :param chunk_size: uncompressed bytes per MCAP chunk before it is closed without a flush.
    """

    def __init__(self, path: PathLike, chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        super().__init__(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        storage = type("_Storage", (_FlushableMcapStorage,), {"chunk_size": int(chunk_size)})
        self.STORAGE_PLUGINS = {StoragePlugin.MCAP: storage}

    @property
    def mcap_path(self) -> Optional[Path]:
        """The MCAP file being written (None before open)."""
        return None if self.storage is None else self.storage.path

    @property
    def unflushed(self) -> int:
        """Messages written since the last flush."""
        return 0 if self.storage is None else self.storage.unflushed

    def flush(self) -> None:
        """Close the current chunk and hand all bytes to the OS: they survive a SIGKILL of this process."""
        if self.storage is not None:
            self.storage.flush()

    def write(self, connection, timestamp: int, data, publish_time: Optional[int] = None) -> None:
        """Write one message (CDR bytes) at log time ``timestamp`` (ns).

        :param publish_time: the MCAP publish time, ns (default: ``timestamp``). The recorder gives its
            system-clock receive time here, as rosbag2 records the send time beside the receive time.
        """
        if publish_time is None:
            super().write(connection, timestamp, data)
            return
        if self.storage is None or connection not in self.connections:
            super().write(connection, timestamp, data)  # raises rosbags' WriterError
            return
        self.storage.write(connection, timestamp, data, publish_time)
        self.counts[connection.id] += 1
        self.min_timestamp = min(timestamp, self.min_timestamp)
        self.max_timestamp = max(timestamp, self.max_timestamp)


_TYPESTORE = None


def jazzy_typestore():
    """rosbags' typestore of ROS 2 Jazzy (message definitions and RIHS01 hashes), created once."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def qos_from_rclpy(profile) -> Qos:
    """An rclpy QoSProfile (e.g. of a discovered publisher) as rosbags' Qos for metadata.yaml."""

    def _t(duration) -> QosTime:
        sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)

    def _enum(cls, value):
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    return Qos(
        _enum(QosHistory, profile.history),
        int(profile.depth),
        _enum(QosReliability, profile.reliability),
        _enum(QosDurability, profile.durability),
        _t(profile.deadline),
        _t(profile.lifespan),
        _enum(QosLiveliness, profile.liveliness),
        _t(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


# --------------------------------------------------------------------------- reading


@dataclass
class BagInfo:
    """What a scan of a bag found.

    :ivar path: the bag directory (or the MCAP file given directly).
    :ivar mcap_path: the MCAP file read.
    :ivar complete: True if the MCAP file was finalised (summary and footer: the recorder was closed).
    :ivar truncated: True if the file stops before its footer (a recorder that was killed), possibly
        inside a record; everything before the last complete chunk was read.
    :ivar types: topic -> message type (``pkg/msg/Type``), every channel, with or without messages.
    :ivar counts: topic -> messages read.
    :ivar start_ns, end_ns: first and last log time read, ns (None without messages).
    :ivar readable_bytes: bytes of the MCAP file up to the last complete record.
    :ivar file_bytes: size of the MCAP file.
    :ivar metadata: the parsed ``metadata.yaml`` (``rosbag2_bagfile_information``), or None.
    """

    path: Path
    mcap_path: Path
    complete: bool = False
    truncated: bool = False
    types: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    readable_bytes: int = 0
    file_bytes: int = 0
    metadata: Optional[dict] = None

    @property
    def message_count(self) -> int:
        """Messages read, all topics."""
        return sum(self.counts.values())


def resolve_mcap(path: PathLike) -> tuple[Path, Path, Optional[dict]]:
    """(bag directory or file, MCAP file, parsed metadata.yaml or None) for a bag directory or an .mcap file.

    :raises BagError: if there is no such bag.
    """
    p = Path(os.fspath(path))
    if p.is_file():
        if p.name == "metadata.yaml":
            p = p.parent
        else:
            return p, p, None
    if not p.is_dir():
        raise BagError(f"{p}: no such bag (neither a rosbag2 directory nor an .mcap file)")
    meta = None
    meta_path = p / "metadata.yaml"
    if meta_path.is_file():
        try:
            meta = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{meta_path}: not a rosbag2 metadata file ({type(exc).__name__})") from None
        files = [p / f for f in meta.get("relative_file_paths", [])]
        mcaps = [f for f in files if f.suffix == ".mcap" and f.is_file()]
        if not mcaps:
            storage = meta.get("storage_identifier", "?")
            raise BagError(f"{p}: bag with storage '{storage}' has no MCAP file (only MCAP bags are read)")
        return p, mcaps[0], meta
    mcaps = sorted(p.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{p}: no metadata.yaml and no .mcap file: not a bag")
    return p, mcaps[0], None


_CLASSES: dict = {}


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Type`` (imported once), or None if it is not installed."""
    if msgtype not in _CLASSES:
        cls = None
        parts = msgtype.split("/")
        if len(parts) == 3:
            try:
                cls = getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2], None)
            except ImportError:
                cls = None
        _CLASSES[msgtype] = cls
    return _CLASSES[msgtype]


class _Decoder:
    """CDR bytes -> rclpy message (installed types) or a rosbags dataclass built from the bag's schema."""

    def __init__(self) -> None:
        from rclpy.serialization import deserialize_message

        self._deserialize = deserialize_message
        self._store = None

    def __call__(self, msgtype: str, schema: Optional[Schema], data: bytes):
        cls = message_class(msgtype)
        if cls is not None:
            return self._deserialize(data, cls)
        if self._store is None:
            from rosbags.typesys import get_types_from_msg

            self._store = get_typestore(Stores.EMPTY)
            self._types_from_msg = get_types_from_msg
        if msgtype not in self._store.fielddefs:
            if schema is None or schema.encoding != "ros2msg":
                raise BagError(f"message type {msgtype} is not installed and the bag has no ros2msg schema for it")
            self._store.register(_types_from_ros2msg(self._types_from_msg, schema.data.decode(), msgtype))
        return self._store.deserialize_cdr(data, msgtype)


def _types_from_ros2msg(types_from_msg, text: str, msgtype: str) -> dict:
    """Types of a concatenated ros2msg schema (main type, then ``MSG: pkg/Type`` sections)."""
    sep = "=" * 80 + "\n"
    sections = text.split(sep)
    types = dict(types_from_msg(sections[0], msgtype))
    for sec in sections[1:]:
        head, _, body = sec.partition("\n")
        name = head.removeprefix("MSG: ").strip()
        if "/msg/" not in name:
            name = name.replace("/", "/msg/", 1)
        types.update(types_from_msg(body, name))
    return types


def _scan(mcap_path: Path, info: BagInfo, topics: Optional[set]) -> Iterator[tuple[Channel, Schema, Message]]:
    """Records of the file in order; stops quietly at a truncated or corrupt tail (sets info.truncated)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[Channel, Optional[Schema]]] = {}
    with open(mcap_path, "rb") as f:
        info.file_bytes = os.fstat(f.fileno()).st_size
        reader = StreamReader(f, validate_crcs=True, record_size_limit=info.file_bytes + 1)
        footer = False
        try:
            for rec in reader.records:
                if isinstance(rec, Message):
                    ch, sch = channels.get(rec.channel_id, (None, None))
                    if ch is None:
                        continue
                    info.counts[ch.topic] = info.counts.get(ch.topic, 0) + 1
                    info.start_ns = rec.log_time if info.start_ns is None else min(info.start_ns, rec.log_time)
                    info.end_ns = rec.log_time if info.end_ns is None else max(info.end_ns, rec.log_time)
                    if topics is None or ch.topic in topics:
                        yield ch, sch, rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel) and rec.id not in channels:
                    sch = schemas.get(rec.schema_id)
                    channels[rec.id] = (rec, sch)
                    info.types.setdefault(rec.topic, sch.name if sch is not None else "")
                    info.counts.setdefault(rec.topic, 0)
                elif isinstance(rec, Footer):
                    footer = True
                # records of a chunk come out after the whole chunk was read: f is past its end
                info.readable_bytes = f.tell()
        except (McapError, struct.error, ValueError, EOFError):  # EndOfFile, CRCValidationError, garbage
            info.truncated = True
        info.complete = footer and not info.truncated


def _open(path: PathLike) -> BagInfo:
    bag, mcap_path, meta = resolve_mcap(path)
    with open(mcap_path, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise BagError(f"{mcap_path}: not an MCAP file (bad magic)")
    return BagInfo(path=bag, mcap_path=mcap_path, metadata=meta)


class BagMessage(NamedTuple):
    """One recorded message.

    :ivar topic: the topic. :ivar type: ``pkg/msg/Type``.
    :ivar log_time: the recorder's receive time on its ROS clock (sim time), ns.
    :ivar publish_time: the recorder's system-clock receive time, ns since the epoch (= log_time for
        bags written without it).
    :ivar msg: the rclpy message (a rosbags dataclass for a type not installed) or the CDR bytes.
    """

    topic: str
    type: str
    log_time: int
    publish_time: int
    msg: object


def read_messages(
    path: PathLike, topics: Optional[Iterable[str]] = None, decode: bool = True, info: Optional[BagInfo] = None
) -> Iterator[BagMessage]:
    """Messages of a bag as :class:`BagMessage`, in recording order; see :func:`read_bag`."""
    opened = _open(path)
    if info is not None:
        for f in fields(BagInfo):
            setattr(info, f.name, getattr(opened, f.name))
        opened = info
    wanted = None if topics is None else set(topics)
    decoder = _Decoder() if decode else None
    for ch, sch, rec in _scan(opened.mcap_path, opened, wanted):
        msgtype = sch.name if sch is not None else ""
        msg = decoder(msgtype, sch, rec.data) if decoder else rec.data
        yield BagMessage(ch.topic, msgtype, rec.log_time, rec.publish_time, msg)


def read_bag(
    path: PathLike, topics: Optional[Iterable[str]] = None, decode: bool = True, info: Optional[BagInfo] = None
) -> Iterator[tuple[str, str, int, object]]:
    """Messages of a bag in the order they were recorded, complete bag or cut short.

    A bag whose recorder was killed has no ``metadata.yaml``, summary or footer; its MCAP file is read
    record by record and the reading stops at the last complete chunk, silently (see ``info.truncated``).

    :param path: a rosbag2 directory or an .mcap file.
    :param topics: only these topics (default: all).
    :param decode: True: rclpy message objects (a rosbags dataclass for a type not installed);
        False: the raw CDR bytes.
    :param info: a :class:`BagInfo` to fill while reading (counts of all topics, complete/truncated);
        its values are final once the iterator is exhausted.
    :return: iterator of (topic, type ``pkg/msg/Type``, log time ns, message or bytes).
    :raises BagError: at the first ``next()`` if the path is not a bag.
    """
    for m in read_messages(path, topics, decode, info):
        yield m.topic, m.type, m.log_time, m.msg


def bag_info(path: PathLike) -> BagInfo:
    """Scan a bag (without decoding): topics, types, message counts, times, complete or truncated.

    :raises BagError: if the path is not a bag.
    """
    info = _open(path)
    for _ in _scan(info.mcap_path, info, set()):
        pass
    return info


def recover_bag(path: PathLike, output: Optional[PathLike] = None) -> BagInfo:
    """Write a complete bag (indexed MCAP + ``metadata.yaml``) from what is readable in ``path``.

    For a recording cut short, so that ``ros2 bag info``/``play`` and Foxglove open it with an index.

    :param path: the bag (directory or .mcap file), complete or truncated.
    :param output: the new bag directory (default: ``<bag>_recovered`` beside it); must not exist.
    :return: the :class:`BagInfo` of the source as read.
    :raises BagError: if ``path`` is not a bag or ``output`` exists.
    """
    info = _open(path)
    out = Path(output) if output is not None else info.path.with_name(info.path.stem + "_recovered")
    if out.exists():
        raise BagError(f"{out}: exists already, not overwriting")
    store = jazzy_typestore()
    writer = BagWriter(out)
    writer.open()
    conns: dict[int, object] = {}
    try:
        for ch, sch, rec in _scan(info.mcap_path, info, None):
            conn = conns.get(ch.id)
            if conn is None:
                msgdef = sch.data.decode() if sch is not None else None
                digest = ch.metadata.get("topic_type_hash") or None
                if msgdef is None or digest is None:
                    msgdef, digest = None, None
                conn = writer.add_connection(
                    ch.topic, sch.name, typestore=store, msgdef=msgdef, rihs01=digest, serialization_format="cdr"
                )
                conns[ch.id] = conn
            writer.write(conn, rec.log_time, rec.data, rec.publish_time)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return info


def main(argv=None) -> int:
    """``python -m octo_ros.recording.bag {info,recover} BAG [OUT]``: print a bag's topics, or recover it."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m octo_ros.recording.bag", description=main.__doc__)
    ap.add_argument("command", choices=["info", "recover"])
    ap.add_argument("bag")
    ap.add_argument("output", nargs="?")
    args = ap.parse_args(argv)
    try:
        info = bag_info(args.bag) if args.command == "info" else recover_bag(args.bag, args.output)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    state = "complete" if info.complete else ("truncated" if info.truncated else "not finalised")
    print(f"{info.mcap_path}: {state}, {info.message_count} messages, {info.readable_bytes}/{info.file_bytes} bytes")
    for topic in sorted(info.types):
        print(f"  {topic}  {info.types[topic]}  {info.counts.get(topic, 0)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
