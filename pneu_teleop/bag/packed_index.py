"""
The MCAP writer's chunk indexes, kept serialized while a bag is recorded.

``mcap.writer.Writer`` keeps one ``ChunkIndex`` object per chunk until ``finish`` writes them
into the summary: about 850 bytes each here (a dataclass and its dict of message-index
offsets). The recorder closes a chunk every ``flush_period`` (20 a second by default), so a
10-minute recording grew by about 10 MB for its index alone. Kept as their serialized
records (145 bytes each with 6 channels: exactly what the summary will hold) they take a sixth of
that, and ``finish`` reads them back one at a time: the file is byte for byte the same.
"""

import io

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.records import ChunkIndex

RECORD_HEADER = 9  # opcode (1 byte) and record length (8 bytes)


class PackedChunkIndexes:
    """A list of ``ChunkIndex`` for the writer: ``append`` packs, iteration unpacks."""

    def __init__(self):
        self._records = bytearray()
        self._count = 0

    def append(self, index: ChunkIndex) -> None:
        """Serialize one chunk index, as the summary will hold it."""
        builder = RecordBuilder()
        index.write(builder)
        self._records += builder.end()
        self._count += 1

    def __len__(self):
        return self._count

    def __iter__(self):
        stream = ReadDataStream(io.BytesIO(bytes(self._records)))
        for _ in range(self._count):
            stream.read(RECORD_HEADER)
            yield ChunkIndex.read(stream)


def pack_chunk_indexes(writer) -> PackedChunkIndexes:
    """
    Make a fresh ``mcap.writer.Writer`` keep its chunk indexes packed.

    :param writer: a writer that has written no chunk yet
    :returns: the packed store it now appends to
    :raises ValueError: when the writer has already indexed a chunk, or is not one this
        mcap version's layout allows to pack
    """
    attribute = '_Writer__chunk_indices'
    current = getattr(writer, attribute, None)
    if not isinstance(current, list) or current:
        raise ValueError('pack_chunk_indexes: needs a fresh mcap Writer (its chunk index '
                         'list, _Writer__chunk_indices, is missing or not empty)')
    packed = PackedChunkIndexes()
    setattr(writer, attribute, packed)
    return packed
