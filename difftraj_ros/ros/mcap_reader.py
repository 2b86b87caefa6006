"""Reading ROS 2 MCAP logs back: complete files only, in log-time order, decoded on demand.

A file without a footer (its writer was killed) is refused with :class:`TruncatedLogError`;
``mcap_recovery.recover`` makes it whole.
"""

import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.opcode import Opcode
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from difftraj_ros.ros.mcap_schema import is_transient_local, message_class

MAGIC = b"\x89MCAP0\r\n"
FOOTER_LENGTH = 20                             # body of the Footer record, bytes
TAIL_LENGTH = 1 + 8 + FOOTER_LENGTH + len(MAGIC)   # Footer record (opcode, length, body) + magic


class TruncatedLogError(ValueError):
    """An MCAP file ends without a footer: its writer was killed or crashed before closing it."""

    def __init__(self, path):
        self.path = path
        super().__init__(
            f"{path}: the MCAP file has no footer, so its writer never closed it (crash, kill or "
            f"full disk); rebuild a readable copy with `difftraj mcap recover {path}` "
            f"(difftraj_ros.ros.mcap_recovery.recover)")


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
