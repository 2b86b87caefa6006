"""ROS 2 MCAP logs: writing rclpy messages, reading them back, and recovering cut-off files.

File format
    What rosbag2 writes and Foxglove, ``rosbags`` and ``mcap_ros2`` read: profile ``ros2``; one
    schema per message type, named ``pkg/msg/Type`` with encoding ``ros2msg`` (the type's .msg
    text followed by every nested type's, see :func:`message_definition`); one channel per
    (topic, type) with encoding ``cdr`` and rosbag2's ``offered_qos_profiles`` metadata (so a
    player knows which topics are transient local); message payloads are the CDR bytes of
    ``rclpy.serialization.serialize_message``. Times are integer nanoseconds.

Crash safety
    A log is unchunked by default and every :meth:`McapLog.write` hands its record to the
    operating system at once, so a crash or SIGKILL of the writing process loses at most the
    message being written. Measured on 2 shared cores with a 3 kB Trajectory: ~11.5 µs per
    ``write_serialized`` flush included (~1 µs of it the flush; rclpy's ``serialize_message``
    takes ~360 µs), and in 20 SIGKILLs at random moments no message whose ``write`` had
    returned was lost. A power loss also needs ``flush(fsync=True)`` (~0.2 ms).

    ``chunked=True`` writes zstd chunks of up to 1 MiB instead (smaller, indexed files; ~13.5 µs
    per message): messages wait in memory until the chunk is full or :meth:`McapLog.flush` is
    called, so the caller flushes after each plan and a crash loses the unflushed messages.
    Unchunked logs are read by a linear scan (the readers keep them in memory to sort them).

    A file whose writer never closed it has no footer: :func:`read_messages` refuses it, and
    :func:`recover` / :func:`recover_in_place` rebuild a complete, indexed file from every
    record that reached the disk whole.
"""

import functools
import importlib
import io
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "difftraj_ros.ros.mcap_log"

MAGIC = b"\x89MCAP0\r\n"
FOOTER_LENGTH = 20                             # body of the Footer record, bytes
TAIL_LENGTH = 1 + 8 + FOOTER_LENGTH + len(MAGIC)   # Footer record (opcode, length, body) + magic
DEFINITION_SEPARATOR = "=" * 80

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

# rosbag2's "never" duration (deadline, lifespan, liveliness lease).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
TRANSIENT_LOCAL_DURABILITIES = ("transient_local", 1)   # rosbag2's YAML name and older enum value

# The records recover() copies, by opcode; the rest (indexes, summary) it rebuilds.
COPIED_RECORDS = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel,
                  Opcode.MESSAGE: Message, Opcode.CHUNK: Chunk, Opcode.METADATA: Metadata,
                  Opcode.ATTACHMENT: Attachment, Opcode.DATA_END: DataEnd}


class TruncatedLogError(ValueError):
    """An MCAP file ends without a footer: its writer was killed or crashed before closing it."""

    def __init__(self, path):
        self.path = path
        super().__init__(
            f"{path}: the MCAP file has no footer, so its writer never closed it (crash, kill or "
            f"full disk); rebuild a readable copy with `difftraj mcap recover {path}` "
            f"(difftraj_ros.ros.mcap_log.recover)")


# --- message types ------------------------------------------------------------------------------

def split_type_name(type_name):
    """``(package, name)`` of ``pkg/msg/Type`` (or ``pkg/Type``); ValueError otherwise."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise ValueError(f"message type {type_name!r}: expected 'package/msg/Type'")


def type_name_of(msg):
    """``pkg/msg/Type`` of an rclpy message instance or class."""
    cls = msg if isinstance(msg, type) else type(msg)
    module = cls.__module__.split(".")
    if len(module) < 2 or module[1] != "msg" or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"{cls.__module__}.{cls.__name__} is not a ROS message class")
    return f"{module[0]}/msg/{cls.__name__}"


def message_class(type_name):
    """The rclpy message class of ``pkg/msg/Type``; ValueError if it is not installed."""
    package, name = split_type_name(type_name)
    try:
        cls = getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"unknown message type {type_name!r}: no Python class {package}.msg.{name}") from exc
    return cls


@functools.cache
def _msg_text(type_name):
    """The installed .msg text of ``pkg/msg/Type``."""
    package, name = split_type_name(type_name)
    try:
        path = Path(get_package_share_directory(package)) / "msg" / f"{name}.msg"
        return path.read_text()
    except (PackageNotFoundError, OSError) as exc:
        raise ValueError(f"unknown message type {type_name!r}: no {package}/msg/{name}.msg in the "
                         f"ament index (is AMENT_PREFIX_PATH set?)") from exc


def _field_types(package, text):
    """The non-primitive field types of a .msg text, as ``pkg/msg/Type``, in order of appearance."""
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = line.split()[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVE_TYPES:
            continue   # constants are always primitive, so they end here too
        if "/" not in base:
            base = f"{package}/{base}"
        nested_package, name = split_type_name(base)
        yield f"{nested_package}/msg/{name}"


@functools.cache
def message_definition(type_name):
    """The rosbag2-style ``ros2msg`` schema text of ``pkg/msg/Type``.

    The type's own .msg text, then for every nested type (depth first, each once) a line of 80
    ``=``, a line ``MSG: pkg/Type`` and that type's .msg text.
    """
    package, name = split_type_name(type_name)
    root = f"{package}/msg/{name}"
    sections = [_msg_text(root)]
    seen = {root}
    pending = list(_field_types(package, sections[0]))[::-1]
    while pending:
        nested = pending.pop()
        if nested in seen:
            continue
        seen.add(nested)
        try:
            text = _msg_text(nested)
        except ValueError as exc:
            raise ValueError(f"{root}: nested type: {exc}") from exc
        nested_package, nested_name = split_type_name(nested)
        sections.append(f"{DEFINITION_SEPARATOR}\nMSG: {nested_package}/{nested_name}\n{text}")
        pending.extend(reversed(list(_field_types(nested_package, text))))
    return "\n".join(section.rstrip("\n") for section in sections) + "\n"


def offered_qos_profiles(transient_local):
    """rosbag2's ``offered_qos_profiles`` channel metadata (YAML): reliable, keep last 10
    (transient local: keep last 1)."""
    profile = {
        "history": "keep_last",
        "depth": 1 if transient_local else 10,
        "reliability": "reliable",
        "durability": "transient_local" if transient_local else "volatile",
        "deadline": dict(INFINITE_DURATION),
        "lifespan": dict(INFINITE_DURATION),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE_DURATION),
        "avoid_ros_namespace_conventions": False,
    }
    return yaml.safe_dump([profile], sort_keys=False)


def is_transient_local(channel_metadata):
    """Whether a channel's ``offered_qos_profiles`` metadata offers transient-local durability."""
    profiles = yaml.safe_load(channel_metadata.get("offered_qos_profiles", "")) or []
    return any(isinstance(p, dict) and p.get("durability") in TRANSIENT_LOCAL_DURABILITIES for p in profiles)


# --- writing -------------------------------------------------------------------------------------

class McapLog:
    """An MCAP file being written; see the module docstring for the format and crash safety.

    ``McapLog(path, chunked=False)`` creates ``path`` (and its parent folders), replacing any
    file there. Use it as a context manager or call :meth:`close`, which writes the summary
    and footer (idempotent). A topic keeps the type and durability of its first message.
    """

    def __init__(self, path, *, chunked=False):
        self.path = Path(path)
        self.chunked = chunked
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        compression = CompressionType.ZSTD if chunked else CompressionType.NONE
        self._writer = Writer(self._file, use_chunking=chunked, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._file.flush()
        self._schema_ids = {}     # type name -> schema id
        self._channels = {}       # (topic, type name) -> (channel id, transient_local)
        self._closed_size = None  # file size once closed
        self.first_log_time_ns = self.last_log_time_ns = None   # of the messages written so far
        self.message_count = 0

    def write(self, topic, msg, log_time_ns=None, transient_local=False, publish_time_ns=None):
        """Log rclpy message ``msg`` on ``topic`` at ``log_time_ns`` (default: now, Unix epoch)."""
        log_time_ns = time.time_ns() if log_time_ns is None else log_time_ns
        self.write_serialized(topic, type_name_of(msg), serialize_message(msg), log_time_ns, transient_local,
                              publish_time_ns)

    def write_serialized(self, topic, type_name, data, log_time_ns, transient_local=False, publish_time_ns=None):
        """Log CDR bytes ``data`` of type ``pkg/msg/Type``.

        Log times never decrease within a file (readers of unindexed files such as ``rosbags``
        require it): a ``log_time_ns`` earlier than the previous message's is raised to it. The
        publish time (default: the log time) is kept as given, e.g. an input's arrival time.
        """
        if self._closed_size is not None:
            raise ValueError(f"{self.path}: the log is closed")
        channel_id = self._channel_id(topic, type_name, transient_local)
        log_time_ns = max(int(log_time_ns), self.last_log_time_ns or 0)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        self._writer.add_message(channel_id, log_time_ns, bytes(data), publish_time=publish_time_ns)
        if self.first_log_time_ns is None:
            self.first_log_time_ns = log_time_ns
        self.last_log_time_ns = log_time_ns
        self.message_count += 1
        if not self.chunked:
            self._file.flush()

    def _channel_id(self, topic, type_name, transient_local):
        key = (topic, type_name)
        if key not in self._channels:
            if type_name not in self._schema_ids:
                definition = message_definition(type_name).encode()
                self._schema_ids[type_name] = self._writer.register_schema(type_name, SCHEMA_ENCODING, definition)
            metadata = {"offered_qos_profiles": offered_qos_profiles(transient_local)}
            channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, self._schema_ids[type_name], metadata)
            self._channels[key] = (channel_id, transient_local)
        channel_id, registered = self._channels[key]
        if registered != transient_local:
            raise ValueError(f"{self.path}: topic {topic!r} was first logged with transient_local={registered}")
        return channel_id

    def flush(self, fsync=False):
        """Write everything buffered (a chunked log closes its open chunk); ``fsync``: also force
        it to the disk (survives a power loss, costs milliseconds)."""
        self._writer.flush()
        if fsync:
            os.fsync(self._file.fileno())

    def close(self):
        """Write the summary and footer and close the file; later calls do nothing."""
        if self._closed_size is not None:
            return
        try:
            self._writer.finish()
            self._closed_size = self._file.tell()
        finally:
            self._file.close()
            if self._closed_size is None:
                self._closed_size = self.path.stat().st_size

    @property
    def bytes_written(self):
        """Size of the file so far, bytes (a chunked log's open chunk not included)."""
        return self._file.tell() if self._closed_size is None else self._closed_size

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


# --- reading -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LoggedMessage:
    """One logged message: ``data`` are its CDR bytes; times in ns."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    transient_local: bool


def has_footer(path):
    """Whether the MCAP file ``path`` ends with a footer record and the closing magic."""
    with open(path, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise ValueError(f"{path}: not an MCAP file (bad magic)")
        size = os.fstat(stream.fileno()).st_size
        if size < len(MAGIC) + TAIL_LENGTH:
            return False
        stream.seek(-TAIL_LENGTH, io.SEEK_END)
        tail = stream.read(TAIL_LENGTH)
    return tail[:9] == struct.pack("<BQ", Opcode.FOOTER, FOOTER_LENGTH) and tail[-len(MAGIC):] == MAGIC


def read_messages(path, topics=None):
    """Iterator of :class:`LoggedMessage` of a complete MCAP file, in log-time order.

    ``topics``: an iterable of topic names to keep (None: all). Raises
    :class:`TruncatedLogError` at once if the file has no footer (see :func:`recover`).
    """
    path = Path(path)
    if not has_footer(path):
        raise TruncatedLogError(path)
    return _iter_messages(path, None if topics is None else list(topics))


def _iter_messages(path, topics):
    transient = {}   # channel id -> transient_local
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(topics=topics):
            if channel.id not in transient:
                transient[channel.id] = is_transient_local(channel.metadata)
            yield LoggedMessage(topic=channel.topic, type_name=schema.name if schema else "",
                                data=message.data, log_time_ns=message.log_time,
                                publish_time_ns=message.publish_time, transient_local=transient[channel.id])


def decode(logged):
    """The rclpy message of a :class:`LoggedMessage`."""
    return deserialize_message(logged.data, message_class(logged.type_name))


# --- recovery ------------------------------------------------------------------------------------

def _complete_records(stream, path):
    """The records of an MCAP stream up to the first one cut off (chunks opened); copies only
    the kinds in COPIED_RECORDS."""
    if stream.read(len(MAGIC)) != MAGIC:
        raise ValueError(f"{path}: not an MCAP file (bad magic)")
    size = os.fstat(stream.fileno()).st_size
    while True:
        prefix = stream.read(9)
        if len(prefix) < 9:
            return
        opcode, length = struct.unpack("<BQ", prefix)
        if stream.tell() + length > size:
            return
        body = stream.read(length)
        record_class = COPIED_RECORDS.get(opcode)
        if record_class is None:
            continue
        body_stream = ReadDataStream(io.BytesIO(body))
        record = Message.read(body_stream, length) if record_class is Message else record_class.read(body_stream)
        if isinstance(record, Chunk):
            yield from breakup_chunk(record, validate_crc=True)
        else:
            yield record


def recover(src, dst):
    """Rewrite every complete record of MCAP file ``src`` (cut off or not) into a new, closed,
    indexed (zstd-chunked) file ``dst``; returns the number of messages recovered.

    Copies the header, schemas, channels (with their metadata), messages (times and sequence
    numbers kept), metadata and attachments; stops at the first incomplete record or at the end
    of the data section. ``dst`` must differ from ``src`` (see :func:`recover_in_place`).
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve() or (dst.exists() and os.path.samefile(src, dst)):
        raise ValueError(f"recover: destination {dst} is the source file; choose another --out, or leave "
                         f"--out out to recover the file in place (the original kept as .bak)")
    with open(src, "rb") as stream:
        records = _complete_records(stream, src)
        header = next(records, None)
        if not isinstance(header, Header):
            raise ValueError(f"{src}: no complete MCAP header record; nothing to recover")
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(dst, "wb") as out:
                count = _copy_records(header, records, Writer(out))
        except BaseException:
            dst.unlink(missing_ok=True)
            raise
    return count


def _copy_records(header, records, writer):
    """Write ``header`` and ``records`` through ``writer`` and finish it; the message count."""
    writer.start(profile=header.profile, library=header.library)
    schema_ids = {0: 0}   # source id -> destination id (0: no schema)
    channel_ids = {}
    count = 0
    for record in records:
        if isinstance(record, DataEnd):
            break
        if isinstance(record, Schema) and record.id not in schema_ids:
            schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in channel_ids:
            channel_ids[record.id] = writer.register_channel(
                record.topic, record.message_encoding, schema_ids[record.schema_id], record.metadata)
        elif isinstance(record, Message):
            writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                               record.publish_time, record.sequence)
            count += 1
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, record.metadata)
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
    writer.finish()
    return count


def recover_in_place(path):
    """Recover MCAP file ``path`` into itself; returns the number of messages recovered.

    Writes ``<path>.recovering``, keeps the original as ``<path>.bak`` (a hard link, refused if
    that exists) and then atomically renames the recovered file onto ``path``, so ``path`` always
    holds either the original or the complete recovered file.
    """
    path = Path(path)
    backup = path.with_name(path.name + ".bak")
    partial = path.with_name(path.name + ".recovering")
    if backup.exists():
        raise FileExistsError(f"recover_in_place: backup {backup} already exists; move it away first")
    count = recover(path, partial)
    os.link(path, backup)
    os.replace(partial, path)
    return count
