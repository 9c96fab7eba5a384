"""MCAP record framing for wtp's recorder and recovery: chunk records, the summary section, the footer."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, MetadataIndex, Schema, Statistics, SummaryOffset

__all__ = ["MAGIC", "chunk_message_counts", "chunk_header", "summary_section"]

MAGIC = b"\x89MCAP0\r\n"


def chunk_header(start_time: int, end_time: int, uncompressed_size: int, compressed_size: int) -> bytes:
    """The head of a zstd Chunk record (opcode, length, times [ns], sizes); its compressed records follow.

    The uncompressed_crc is 0 (not computed): the zstd frame carries a checksum of the content
    instead, checked on decompression."""
    body = (struct.pack("<QQQI", start_time, end_time, uncompressed_size, 0)
            + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", compressed_size))
    return struct.pack("<BQ", Opcode.CHUNK, len(body) + compressed_size) + body


def summary_section(summary_start: int, data_crc: int, schemas: Sequence[Schema], channels: Sequence[Channel],
                     chunk_indexes: Sequence[ChunkIndex], message_counts: Mapping[int, int],
                     time_range: Sequence[int] | None, metadata_indexes: Sequence[MetadataIndex]) -> bytes:
    """DataEnd, the summary section (schemas, channels, statistics, chunk and metadata indexes,
    summary offsets), the footer and the closing magic, laid out as the mcap Writer does;
    `summary_start` is the file offset where DataEnd goes."""
    data_end = RecordBuilder()
    DataEnd(data_section_crc=data_crc).write(data_end)  # crc of every byte before DataEnd
    data_end_bytes = data_end.end()
    summary_start += len(data_end_bytes)
    builder = RecordBuilder()
    offsets = []

    def group(opcode: Opcode, records: Sequence) -> None:
        start = builder.count
        for record in records:
            record.write(builder)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                     group_length=builder.count - start))

    start_time, end_time = time_range or (0, 0)
    statistics = Statistics(message_count=sum(message_counts.values()), schema_count=len(schemas),
                            channel_count=len(channels), attachment_count=0, metadata_count=len(metadata_indexes),
                            chunk_count=len(chunk_indexes), message_start_time=start_time,
                            message_end_time=end_time, channel_message_counts=dict(message_counts))
    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    group(Opcode.STATISTICS, [statistics])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + builder.count
    for offset in offsets:
        offset.write(builder)
    summary = builder.end()
    footer_prefix = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_prefix, zlib.crc32(summary))
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=summary_crc).write(footer)
    return data_end_bytes + summary + footer.end() + MAGIC


def chunk_message_counts(record: Chunk) -> dict[int, int]:
    """Channel id -> number of messages in a chunk record (decompressed and CRC-checked)."""
    if record.compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(record.data, max_output_size=record.uncompressed_size)
    elif record.compression == "":
        data = record.data
    else:
        raise ValueError(f"unsupported compression {record.compression!r}")
    if record.uncompressed_crc and zlib.crc32(data) != record.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    counts: dict[int, int] = {}
    position = 0
    while position < len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        if opcode == Opcode.MESSAGE:
            (channel_id,) = struct.unpack_from("<H", data, position + 9)
            counts[channel_id] = counts.get(channel_id, 0) + 1
        position += 9 + length
    return counts
