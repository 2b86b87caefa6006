"""Recovering a cut-off MCAP file (crash, SIGKILL, full disk): every record that reached the disk
whole, rewritten into a complete, indexed file (``difftraj mcap recover``)."""

import io
import os
import struct
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer

from difftraj_ros.ros.mcap_reader import MAGIC

# The records recover() copies, by opcode; the rest (indexes, summary) it rebuilds.
COPIED_RECORDS = {Opcode.HEADER: Header, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel,
                  Opcode.MESSAGE: Message, Opcode.CHUNK: Chunk, Opcode.METADATA: Metadata,
                  Opcode.ATTACHMENT: Attachment, Opcode.DATA_END: DataEnd}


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
