"""
Read a bag written by this package (or by rosbag2 with MCAP storage).

:func:`open_bag` gives the ``metadata.yaml`` document, the MCAP summary (statistics,
channels, schemas), this package's run records and the messages, in file order
(a linear scan: no index needed) or through the index.
"""

from dataclasses import dataclass
import pathlib
import struct

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.recover import find_mcap
import yaml


@dataclass
class Record:
    """One recorded message."""

    topic: str
    data: bytes
    log_time: int
    publish_time: int
    sequence: int


class Bag:
    """
    An open bag.

    :param path: the bag directory (or its MCAP file)
    :raises BagError: when there is no readable, finished bag there (see ``recover``)
    """

    def __init__(self, path):
        self.mcap_path = find_mcap(path)
        self.path = self.mcap_path.parent
        meta = self.path / bag_format.METADATA_FILE
        self.metadata = None
        if meta.exists():
            document = yaml.safe_load(meta.read_text(encoding='utf-8')) or {}
            self.metadata = document.get('rosbag2_bagfile_information')
        try:
            with open(self.mcap_path, 'rb') as stream:
                reader = make_reader(stream)
                self.header = reader.get_header()
                self.summary = reader.get_summary()
                self.records = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except (McapError, struct.error, ValueError, KeyError) as error:
            raise bag_format.BagError(
                f'{self.mcap_path}: not a finished MCAP file ({error}); a killed recording is '
                f'repaired by "pneu-teleop recover"') from error
        if self.summary is None:
            raise bag_format.BagError(f'{self.mcap_path}: no summary section; a killed '
                                      f'recording is repaired by "pneu-teleop recover"')
        self.topics = {channel.topic: self.summary.schemas[channel.schema_id].name
                       for channel in self.summary.channels.values()}

    @property
    def run(self):
        """Return this package's run record ({} for a bag from elsewhere)."""
        return self.records.get(bag_format.RUN_RECORD, {})

    @property
    def scenario_text(self):
        """Return the scenario's parameter file as recorded, or ``None``."""
        return self.records.get(bag_format.SCENARIO_RECORD, {}).get('parameters.yaml')

    def statistics_counts(self):
        """
        Return the message count per topic from the MCAP statistics record.

        :returns: {topic: count}
        """
        channels = self.summary.channels
        return {channels[cid].topic: count
                for cid, count in self.summary.statistics.channel_message_counts.items()}

    def metadata_counts(self):
        """
        Return the message count per topic from ``metadata.yaml``.

        :returns: {topic: count}, or ``None`` without ``metadata.yaml``
        """
        if self.metadata is None:
            return None
        return {entry['topic_metadata']['name']: entry['message_count']
                for entry in self.metadata['topics_with_message_count']}

    def scan(self):
        """
        Yield every message in file order by reading the file from start to end.

        :returns: an iterator of :class:`Record`
        """
        channels = {}
        with open(self.mcap_path, 'rb') as stream:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    yield Record(channels[record.channel_id], record.data, record.log_time,
                                 record.publish_time, record.sequence)

    def messages(self, topics=None):
        """
        Yield messages in log-time order through the index.

        :param topics: topic names to read (default: all)
        :returns: an iterator of :class:`Record`
        """
        with open(self.mcap_path, 'rb') as stream:
            reader = make_reader(stream)
            for _schema, channel, message in reader.iter_messages(
                    topics=list(topics) if topics is not None else None,
                    log_time_order=True):
                yield Record(channel.topic, message.data, message.log_time,
                             message.publish_time, message.sequence)


def open_bag(path):
    """
    Open a bag.

    :param path: the bag directory (or its MCAP file)
    :returns: a :class:`Bag`
    :raises BagError: when it cannot be read
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise bag_format.BagError(f'{path}: no such bag')
    return Bag(path)
