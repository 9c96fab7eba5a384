"""Finishing an unfinished recording NAME.part (its process died before `close()`) as NAME."""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Metadata, MetadataIndex, Schema

from wtp.recording.channels import PART_SUFFIX, RecordingError
from wtp.recording.framing import MAGIC, chunk_message_counts, summary_section

__all__ = ["NothingRecorded", "recover_recording"]


class NothingRecorded(RecordingError):
    """The unfinished recording holds no message: its process died before it had written any (an empty file, a
    header cut short, channels and no chunk); `found` says which."""

    def __init__(self, path: object, found: str):
        self.found = found
        super().__init__(path, f"{found}: nothing to recover")


def recover_recording(part_path: str | os.PathLike, rename: bool = True) -> Path:
    """Turns an unfinished recording NAME.part (its process died before `close()`) into NAME.

    Keeps the header, schemas, channels, metadata and every complete chunk with all its message
    indexes; drops a torn tail; writes the summary; renames atomically. Returns the final path,
    or raises a RecordingError when the file is not an unfinished MCAP recording. `rename=False`:
    the summary is written but the file keeps its NAME.part (a readable recording), for a caller
    that renames it once what it derives from it is written; recovering it again gives the same file.
    """
    part_path = Path(part_path)
    if not part_path.name.endswith(PART_SUFFIX) or not part_path.is_file():
        raise RecordingError(part_path, f"not an unfinished recording (expected an existing NAME{PART_SUFFIX})")
    final = part_path.with_name(part_path.name[: -len(PART_SUFFIX)])
    data = part_path.read_bytes()
    if MAGIC.startswith(data):  # killed before the file's first bytes were out
        raise NothingRecorded(part_path, "an empty file")
    if not data.startswith(MAGIC):
        raise RecordingError(part_path, "not an MCAP file (bad magic)")
    schemas: list[Schema] = []
    channels: list[Channel] = []
    metadata_indexes: list[MetadataIndex] = []
    chunk_indexes: list[ChunkIndex] = []
    counts: dict[int, int] = {}
    time_range: list[int] | None = None
    good_end = position = len(MAGIC)
    pending: tuple[int, int, Chunk, dict[int, int]] | None = None  # chunk offset, length, record, its counts
    indexes: dict[int, tuple[int, int]] = {}  # channel id -> (offset, entries) of the pending chunk

    def settle() -> bool:
        """Books the pending chunk if all its message indexes are there; False if it is torn."""
        nonlocal pending, good_end, time_range
        if pending is None:
            return True
        offset, length, record, chunk_counts = pending
        if {c: n for c, (_, n) in indexes.items()} != chunk_counts:
            return False
        index_length = position - offset - length
        chunk_indexes.append(ChunkIndex(
            message_start_time=record.message_start_time, message_end_time=record.message_end_time,
            chunk_start_offset=offset, chunk_length=length,
            message_index_offsets={c: o for c, (o, _) in indexes.items()}, message_index_length=index_length,
            compression=record.compression, compressed_size=len(record.data),
            uncompressed_size=record.uncompressed_size))
        for channel_id, n in chunk_counts.items():
            counts[channel_id] = counts.get(channel_id, 0) + n
        span = [record.message_start_time, record.message_end_time]
        time_range = span if time_range is None else [min(time_range[0], span[0]), max(time_range[1], span[1])]
        good_end = position
        pending = None
        indexes.clear()
        return True

    while position + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        end = position + 9 + length
        if end > len(data):
            break  # torn record
        body = ReadDataStream(io.BytesIO(data[position + 9:end]))
        try:
            if opcode == Opcode.MESSAGE_INDEX and pending is not None:
                channel_id, records_length = struct.unpack_from("<HI", data, position + 9)
                indexes[channel_id] = (position, records_length // 16)
                position = end
                continue
            if not settle():
                break
            if opcode == Opcode.CHUNK:
                record = Chunk.read(body)
                pending = (position, end - position, record, chunk_message_counts(record))
            elif opcode == Opcode.SCHEMA:
                schemas.append(Schema.read(body))
            elif opcode == Opcode.CHANNEL:
                channels.append(Channel.read(body))
            elif opcode == Opcode.METADATA:
                metadata_indexes.append(MetadataIndex(offset=position, length=end - position,
                                                      name=Metadata.read(body).name))
            elif opcode != Opcode.HEADER:
                break  # DataEnd, a footer or something a wtp recorder does not write: stop there
        except (struct.error, ValueError, zstandard.ZstdError, McapError, UnicodeDecodeError):
            break
        position = end
        if pending is None:
            good_end = position
    settle()
    if not channels:
        raise NothingRecorded(part_path, "no channels")
    if not any(counts.values()):
        raise NothingRecorded(part_path, "no complete message")
    summary = summary_section(good_end, zlib.crc32(data[:good_end]), schemas, channels, chunk_indexes,
                              {ch.id: counts.get(ch.id, 0) for ch in channels}, time_range, metadata_indexes)
    try:
        with open(part_path, "r+b") as f:
            f.truncate(good_end)
            f.seek(good_end)
            f.write(summary)
            f.flush()
            os.fsync(f.fileno())
    except OSError as error:  # a full disk: its chunks are as they were (a torn summary is cut again next time)
        raise RecordingError(part_path, f"cannot write its summary ({error.strerror or error}); its chunks are kept: "
                                        f"make room and run `wtp recover` again") from None
    if not rename:
        return part_path
    os.replace(part_path, final)
    return final
