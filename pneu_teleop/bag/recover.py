"""
``pneu-teleop recover BAG``: turn the MCAP file of a killed recorder into a valid bag.

A recorder killed mid-run leaves its MCAP file without summary, index or footer, possibly
ending inside a chunk, and no ``metadata.yaml``. The scan below walks the file's records
from the start and keeps every record that is complete (a chunk also needs a valid CRC);
it stops at the first one that is not. Chunks are written in order and only whole, so
what it keeps is an exact prefix of the messages that were written. The kept records are
rewritten into a new, indexed MCAP file with ``metadata.yaml``; the damaged file is kept
beside it as ``<name>_0.mcap.damaged``.
"""

from dataclasses import dataclass, field
import io
import pathlib
import struct

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, CRCValidationError
from mcap.writer import CompressionType, Writer
from pneu_teleop.bag import format as bag_format
import yaml

MAGIC = b'\x89MCAP0\r\n'


@dataclass
class Scan:
    """What a scan of an MCAP file found."""

    schemas: dict = field(default_factory=dict)     # id -> Schema
    channels: dict = field(default_factory=dict)    # id -> Channel
    messages: list = field(default_factory=list)    # Message, in file order
    metadata: list = field(default_factory=list)    # Metadata, in file order
    profile: str = ''
    kept_bytes: int = 0
    complete: bool = False
    stop_reason: str = ''


@dataclass
class RecoveryReport:
    """What ``recover`` did."""

    bag: pathlib.Path
    messages: int
    counts: dict
    kept_bytes: int
    file_bytes: int
    damaged_file: pathlib.Path = None
    already_valid: bool = False
    stop_reason: str = ''
    last_log_time: int = None


def scan_file(path):
    """
    Read every complete record of an MCAP file, stopping at the first incomplete one.

    :param path: the MCAP file
    :returns: a :class:`Scan`
    :raises BagError: when the file is not MCAP at all
    """
    data = pathlib.Path(path).read_bytes()
    scan = Scan()
    if len(data) < len(MAGIC) and MAGIC.startswith(data):
        # killed before the writer's first flush: nothing was recorded
        scan.stop_reason = f'file ends inside the magic bytes ({len(data)} bytes)'
        return scan
    if data[:len(MAGIC)] != MAGIC:
        raise bag_format.BagError(f'{path}: not an MCAP file (no magic bytes)')
    offset = len(MAGIC)
    scan.kept_bytes = offset
    while True:
        if offset + 9 > len(data):
            scan.stop_reason = f'file ends inside a record header at byte {offset}'
            break
        opcode = data[offset]
        (length,) = struct.unpack_from('<Q', data, offset + 1)
        end = offset + 9 + length
        if end > len(data):
            scan.stop_reason = (f'file ends inside a record (opcode 0x{opcode:02x}) at byte '
                                f'{offset} of {len(data)}')
            break
        body = ReadDataStream(io.BytesIO(data[offset + 9:end]))
        try:
            if not _take(scan, opcode, body, length):
                scan.complete = True
                scan.kept_bytes = end
                break
        except (CRCValidationError, struct.error, ValueError, UnicodeDecodeError) as error:
            scan.stop_reason = f'damaged record at byte {offset}: {error}'
            break
        offset = end
        scan.kept_bytes = end
    return scan


def _take(scan, opcode, body, length):
    """Add one record to the scan; False at the end of the data section."""
    if opcode == Opcode.HEADER:
        (size,) = struct.unpack('<I', body.read(4))
        scan.profile = body.read(size).decode()
    elif opcode == Opcode.CHUNK:
        records = breakup_chunk(Chunk.read(body), validate_crc=True)
        for record in records:
            _add(scan, record)
    elif opcode == Opcode.SCHEMA:
        _add(scan, Schema.read(body))
    elif opcode == Opcode.CHANNEL:
        _add(scan, Channel.read(body))
    elif opcode == Opcode.MESSAGE:
        _add(scan, Message.read(body, length))
    elif opcode == Opcode.METADATA:
        _add(scan, Metadata.read(body))
    elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
        return False
    return True


def _add(scan, record):
    if isinstance(record, Schema):
        scan.schemas[record.id] = record
    elif isinstance(record, Channel):
        scan.channels[record.id] = record
    elif isinstance(record, Message):
        scan.messages.append(record)
    elif isinstance(record, Metadata):
        scan.metadata.append(record)


def find_mcap(bag):
    """
    Return a bag's MCAP file.

    :param bag: the bag directory (or the MCAP file itself)
    :returns: the path
    :raises BagError: when there is none
    """
    bag = pathlib.Path(bag)
    if bag.is_file():
        return bag
    candidate = bag / bag_format.bag_file_name(bag)
    if candidate.is_file():
        return candidate
    found = sorted(bag.glob('*.mcap'))
    if len(found) == 1:
        return found[0]
    raise bag_format.BagError(f'{bag}: no bag here (expected {candidate.name})')


def recover(bag):
    """
    Repair a bag in place: index its MCAP file and write ``metadata.yaml``.

    A bag that is already complete (footer and ``metadata.yaml``) is left untouched.

    :param bag: the bag directory
    :returns: a :class:`RecoveryReport`
    :raises BagError: when it holds no MCAP file
    """
    bag = pathlib.Path(bag)
    mcap_path = find_mcap(bag)
    bag_dir = mcap_path.parent
    scan = scan_file(mcap_path)
    size = mcap_path.stat().st_size
    counts = _counts(scan)
    last = max((m.log_time for m in scan.messages), default=None)
    report = RecoveryReport(bag_dir, len(scan.messages), counts, scan.kept_bytes, size,
                            stop_reason=scan.stop_reason or 'complete', last_log_time=last)
    if scan.complete and (bag_dir / bag_format.METADATA_FILE).exists():
        report.already_valid = True
        return report
    damaged = _aside(mcap_path)
    custom = {'recovered': 'true', 'recovered_messages': str(len(scan.messages)),
              'damaged_file': damaged.name, 'stop_reason': report.stop_reason}
    times = [m.log_time for m in scan.messages]
    document = bag_format.bag_metadata(mcap_path.name, _topics(scan), counts,
                                       min(times, default=None), max(times, default=0), custom)
    partial = mcap_path.with_name(mcap_path.name + '.partial')
    _rewrite(scan, partial, document)
    mcap_path.rename(damaged)
    partial.rename(mcap_path)
    report.damaged_file = damaged
    bag_format.write_metadata_file(bag_dir, document)
    return report


def _topics(scan):
    topics = []
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '') or '[]')
        topics.append((channel.topic, schema.name if schema else '', qos or []))
    return topics


def _counts(scan):
    counts = dict.fromkeys((channel.topic for channel in scan.channels.values()), 0)
    for message in scan.messages:
        channel = scan.channels.get(message.channel_id)
        if channel is not None:
            counts[channel.topic] += 1
    return counts


def _aside(path):
    candidate = path.with_name(path.name + '.damaged')
    index = 1
    while candidate.exists():
        candidate = path.with_name(f'{path.name}.damaged.{index}')
        index += 1
    return candidate


def _rewrite(scan, path, document):
    """Write the scanned records as a complete MCAP file."""
    with open(path, 'wb') as stream:
        writer = Writer(stream, compression=CompressionType.NONE)
        writer.start(profile=scan.profile or bag_format.PROFILE,
                     library=f'pneu_teleop {bag_format.package_version()} recover')
        schema_ids, channel_ids = {}, {}
        for schema in scan.schemas.values():
            schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                           schema.data)
        for channel in scan.channels.values():
            channel_ids[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding,
                schema_ids.get(channel.schema_id, 0), dict(channel.metadata))
        for record in scan.metadata:
            if record.name != bag_format.ROSBAG2_RECORD:
                writer.add_metadata(record.name, dict(record.metadata))
        for message in scan.messages:
            if message.channel_id in channel_ids:
                writer.add_message(channel_ids[message.channel_id], message.log_time,
                                   message.data, message.publish_time, message.sequence)
        info = bag_format.metadata_text(document['rosbag2_bagfile_information']).strip()
        writer.add_metadata(bag_format.ROSBAG2_RECORD, {'serialized_metadata': info})
        writer.finish()
