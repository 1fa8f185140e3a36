"""
Write a rosbag2 bag (MCAP storage) that survives its writer being killed.

Messages go into MCAP chunks; :meth:`BagWriter.flush` closes the open chunk and hands it to
the kernel, so a process killed at any moment (SIGKILL included) leaves every flushed chunk
on disk and loses only what arrived since the last flush. The recorder flushes every
``flush_period`` (50 ms by default) and whenever a chunk reaches ``chunk_size``;
``pneu-teleop recover`` turns such a file back into an indexed bag. Data is not fsync'ed
while recording (a killed process does not lose the page cache; a power cut would), only
at :meth:`BagWriter.close`.
"""

import os
import pathlib

from mcap.writer import CompressionType, Writer
from pneu_teleop.bag import format as bag_format
from pneu_teleop.bag.packed_index import pack_chunk_indexes

COMPRESSIONS = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}


class BagWriter:
    """
    One bag directory, one MCAP file, written in the rosbag2 layout of DESIGN section 8.

    :param bag_dir: the directory to create (it must not exist)
    :param chunk_size: bytes after which a chunk is closed even between flushes
    :param compression: ``none``, ``zstd`` or ``lz4`` (per chunk)
    :raises BagExistsError: when ``bag_dir`` exists
    :raises BagError: when it cannot be created
    """

    def __init__(self, bag_dir, chunk_size=1 << 20, compression='none'):
        self.path = pathlib.Path(bag_dir)
        if self.path.exists():
            raise bag_format.BagExistsError(f'{self.path}: exists; a bag is never '
                                            f'overwritten (choose another name)')
        try:
            self.path.mkdir(parents=True)
            self.file_name = bag_format.bag_file_name(self.path)
            self._stream = open(self.path / self.file_name, 'xb')
        except OSError as error:
            raise bag_format.BagError(f'{self.path}: cannot create the bag: {error.strerror}') \
                from error
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=COMPRESSIONS[compression])
        # a chunk every flush_period: their indexes are the one thing that grows
        self.chunk_indexes = pack_chunk_indexes(self._writer)
        self._writer.start(profile=bag_format.PROFILE,
                           library=f'pneu_teleop {bag_format.package_version()}')
        self._stream.flush()  # the header is on disk before any message can be
        self._schemas = {}
        self.topics = []          # [(name, type, qos)] in channel order
        self.channels = {}        # topic name -> channel id
        self.counts = {}
        self.start_ns = None
        self.end_ns = None
        self.closed = False

    def add_topic(self, name, type_name, qos_profiles):
        """
        Register a topic (its schema once per type, its channel with QoS and type hash).

        :param name: the topic name
        :param type_name: e.g. ``sensor_msgs/msg/JointState``
        :param qos_profiles: the offered QoS, a list of dicts (:func:`format.qos_profile`)
        :returns: the channel id
        """
        if name in self.channels:
            return self.channels[name]
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=bag_format.SCHEMA_ENCODING,
                data=bag_format.message_definition(type_name).encode())
        channel = self._writer.register_channel(
            topic=name, message_encoding=bag_format.MESSAGE_ENCODING, schema_id=schema,
            metadata={'offered_qos_profiles': bag_format.qos_text(qos_profiles),
                      'topic_type_hash': bag_format.type_hash(type_name)})
        self.channels[name] = channel
        self.topics.append((name, type_name, list(qos_profiles)))
        self.counts[name] = 0
        return channel

    def write(self, topic, data, log_time, publish_time, sequence=0):
        """
        Add one serialized message.

        :param topic: a registered topic name
        :param data: the CDR bytes, as published
        :param log_time: receive time (ns since the epoch; sim time offline)
        :param publish_time: the publisher's source timestamp (ns; sim time offline)
        :param sequence: the publisher's sequence number (0 if unknown), < 2**32
        """
        self._writer.add_message(self.channels[topic], log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=sequence & 0xFFFFFFFF)
        self.counts[topic] += 1
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time

    def add_metadata(self, name, data):
        """
        Write a metadata record now (it survives a kill once flushed).

        :param name: the record name
        :param data: {str: str}
        """
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._stream.flush()

    def flush(self):
        """Close the open chunk and hand everything written so far to the kernel."""
        self._writer.flush()

    def document(self, custom_data=None):
        """
        Return the bag's metadata document as it stands.

        :param custom_data: {str: str} for ``custom_data``
        :returns: the rosbag2 metadata dict
        """
        return bag_format.bag_metadata(self.file_name, self.topics, self.counts, self.start_ns,
                                       self.end_ns, custom_data)

    def close(self, custom_data=None):
        """
        Finish the MCAP file (index, statistics, rosbag2 record) and write ``metadata.yaml``.

        :param custom_data: {str: str} stored in ``metadata.yaml``'s ``custom_data``
        :returns: the metadata document written
        """
        if self.closed:
            return None
        self.closed = True
        document = self.document(custom_data)
        info = bag_format.metadata_text(document['rosbag2_bagfile_information'])
        self._writer.add_metadata(bag_format.ROSBAG2_RECORD, {'serialized_metadata': info.strip()})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        bag_format.write_metadata_file(self.path, document)
        return document

    def abandon(self):
        """Close the file without finishing it (after a write error); ``recover`` repairs it."""
        self.closed = True
        try:
            self._stream.close()
        except OSError:
            pass  # the disk that failed the write may fail the close: nothing more to save
