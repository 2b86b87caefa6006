"""Writing ROS 2 MCAP logs: rclpy messages (or their CDR bytes) into one file, crash-safe.

File format
    What rosbag2 writes (``mcap_schema.py``): message payloads are the CDR bytes of
    ``rclpy.serialization.serialize_message``; times are integer nanoseconds.

Crash safety
    A log is unchunked by default and every :meth:`McapLog.write` hands its record to the
    operating system at once, so a crash or SIGKILL of the writing process loses at most the
    message being written. Measured on 2 shared cores with a 3 kB Trajectory: ~11.5 µs per
    ``write_serialized`` flush included (~1 µs of it the flush; rclpy's ``serialize_message``
    takes ~360 µs), and in 20 SIGKILLs at random moments no message whose ``write`` had
    returned was lost. A power loss also needs ``flush(fsync=True)`` (~0.2 ms).

    ``chunked=True`` writes zstd chunks of up to 1 MiB instead (smaller, indexed files; ~13.5 µs
    per message): messages wait in memory until the chunk is full or :meth:`McapLog.flush` is
    called, so the caller flushes after each batch (``plan_log.py``: each plan) and a crash loses
    the unflushed messages. Unchunked logs are read by a linear scan (the readers keep them in
    memory to sort them); chunked ones through their index.

    A file whose writer never closed it has no footer: ``mcap_reader.read_messages`` refuses it,
    and ``mcap_recovery.recover`` rebuilds a complete, indexed file from every record that
    reached the disk whole.
"""

import os
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer
from rclpy.serialization import serialize_message

from difftraj_ros.ros.mcap_schema import (
    MESSAGE_ENCODING,
    PROFILE,
    SCHEMA_ENCODING,
    message_definition,
    offered_qos_profiles,
    type_name_of,
)

LIBRARY = "difftraj_ros.ros.mcap_writer"
CHUNK_SIZE = 1024 * 1024   # bytes of messages per chunk at most (the mcap writer closes a fuller one)
# A chunk's index record in the summary: ~77 bytes and 10 per channel (measured with 6 channels: 137).
CHUNK_INDEX_BYTES, CHUNK_INDEX_BYTES_PER_CHANNEL = 100, 10


class McapLog:
    """An MCAP file being written; see the module docstring for the format and crash safety.

    ``McapLog(path, chunked=False)`` creates ``path`` (and its parent folders), replacing any
    file there; when even its header cannot be written (a full disk) the file is removed again.
    Use it as a context manager or call :meth:`close`, which writes the summary and footer
    (idempotent). A topic keeps the type and durability of its first message.
    """

    def __init__(self, path, *, chunked=False):
        self.path = Path(path)
        self.chunked = chunked
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        compression = CompressionType.ZSTD if chunked else CompressionType.NONE
        self._writer = Writer(self._file, use_chunking=chunked, compression=compression, chunk_size=CHUNK_SIZE)
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._file.flush()
        except OSError:
            self.discard()
            raise
        self._schema_ids = {}     # type name -> schema id
        self._channels = {}       # (topic, type name) -> (channel id, transient_local)
        self._closed_size = None  # file size once closed
        self.first_log_time_ns = self.last_log_time_ns = None   # of the messages written so far
        self.message_count = 0
        self.chunk_count = 0      # chunks written (chunked); the open one not included
        self._open_chunk_bytes = 0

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
        if self.chunked:
            self._open_chunk_bytes += len(data)
        else:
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
        self.chunk_count += -(-self._open_chunk_bytes // CHUNK_SIZE)
        self._open_chunk_bytes = 0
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

    def discard(self):
        """Close and remove the file without a summary (a log nothing of value reached)."""
        try:
            self._file.close()
        except OSError:
            pass   # the buffer could not be written either: it is removed anyway
        self._closed_size = 0
        self.path.unlink(missing_ok=True)

    def chunk_index_bytes(self, more_bytes=0):
        """An upper bound of the bytes the chunk indexes will take in the summary, with ``more_bytes``
        of messages yet to be written and flushed (0 for an unchunked log)."""
        if not self.chunked:
            return 0
        chunks = self.chunk_count + -(-(self._open_chunk_bytes + more_bytes) // CHUNK_SIZE)
        return chunks * (CHUNK_INDEX_BYTES + CHUNK_INDEX_BYTES_PER_CHANNEL * max(len(self._channels), 1))

    @property
    def bytes_written(self):
        """Size of the file so far, bytes (a chunked log's open chunk not included)."""
        return self._file.tell() if self._closed_size is None else self._closed_size

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
