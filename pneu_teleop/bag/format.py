"""
The rosbag2 layout of DESIGN section 8, shared by the writer, the reader and ``recover``.

A bag is a directory holding ``metadata.yaml`` (rosbag2 version 9) and ``<name>_0.mcap``:
profile ``ros2``, one ``ros2msg`` schema per type with every nested definition (from the
``rosbags`` type store of Jazzy), message encoding ``cdr``, channel metadata
``offered_qos_profiles`` (YAML text) and ``topic_type_hash`` (RIHS01), as rosbag2's MCAP
storage plugin writes them. Nothing here imports rclpy.
"""

import functools
from importlib import metadata as importlib_metadata
import io
import pathlib

import yaml

VERSION = 9
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_FILE = 'metadata.yaml'
# mcap metadata records written by this package (besides rosbag2's own 'rosbag2')
RUN_RECORD = 'pneu_teleop.run'
SCENARIO_RECORD = 'pneu_teleop.scenario'
RECORDER_RECORD = 'pneu_teleop.recorder'
ROSBAG2_RECORD = 'rosbag2'

# an infinite rmw duration, as rosbag2 writes it
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


class BagError(OSError):
    """A bag cannot be written, read or repaired."""


class BagExistsError(BagError, FileExistsError):
    """The recorder never overwrites a bag."""


def package_version():
    """
    Return this package's version.

    :returns: e.g. ``'0.1.0'``, or ``'unknown'`` when it is not installed
    """
    try:
        return importlib_metadata.version('pneu_teleop')
    except importlib_metadata.PackageNotFoundError:
        return 'unknown'


@functools.lru_cache(maxsize=None)
def _typestore():
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=None)
def message_definition(type_name):
    """
    Return the ``ros2msg`` schema text of a message type, with every nested definition.

    :param type_name: e.g. ``sensor_msgs/msg/JointState``
    :returns: the text (nested types after ``=====`` separators and ``MSG:`` lines)
    :raises BagError: for a type the Jazzy type store does not know
    """
    try:
        text, _ = _typestore().generate_msgdef(type_name, ros_version=2)
    except KeyError as error:
        raise BagError(f'unknown message type {type_name!r}') from error
    return text


def deserialize(data, type_name):
    """
    Decode CDR bytes of a known type without rclpy (the ``rosbags`` Jazzy type store).

    :param data: the CDR bytes
    :param type_name: e.g. ``diagnostic_msgs/msg/DiagnosticArray``
    :returns: the message, with the ROS field names
    """
    return _typestore().deserialize_cdr(bytes(data), type_name)


@functools.lru_cache(maxsize=None)
def type_hash(type_name):
    """
    Return the RIHS01 type description hash of a message type (as rclpy reports it).

    :param type_name: e.g. ``sensor_msgs/msg/JointState``
    :returns: ``RIHS01_<64 hex digits>``
    """
    return _typestore().hash_rihs01(type_name)


def qos_profile(reliability='reliable', durability='volatile', history='keep_last', depth=10):
    """
    Describe a QoS profile as rosbag2 version 9 writes it (durations infinite).

    :param reliability: ``reliable`` or ``best_effort``
    :param durability: ``volatile`` or ``transient_local``
    :param history: ``keep_last``, ``keep_all`` or ``unknown``
    :param depth: the history depth
    :returns: the dict
    """
    return {'history': history, 'depth': int(depth), 'reliability': reliability,
            'durability': durability, 'deadline': dict(INFINITE), 'lifespan': dict(INFINITE),
            'liveliness': 'automatic', 'liveliness_lease_duration': dict(INFINITE),
            'avoid_ros_namespace_conventions': False}


def qos_text(profiles):
    """
    Serialise offered QoS profiles for an MCAP channel's metadata, as rosbag2 does.

    :param profiles: a list of dicts from :func:`qos_profile`
    :returns: YAML text
    """
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False)


def bag_file_name(bag_dir):
    """
    Return the name of a bag's (only) MCAP file.

    :param bag_dir: the bag directory
    :returns: ``<directory name>_0.mcap``
    """
    return f'{pathlib.Path(bag_dir).name}_0.mcap'


def bag_metadata(file_name, topics, counts, start_ns, end_ns, custom_data=None):
    """
    Build the rosbag2 (version 9) metadata document of a one-file bag.

    :param file_name: the MCAP file's name, relative to the bag directory
    :param topics: [(name, type, [QoS dicts])] in channel order
    :param counts: {topic name: message count}
    :param start_ns: the earliest log time (ns), or ``None`` for an empty bag
    :param end_ns: the latest log time (ns)
    :param custom_data: {str: str} or ``None``
    :returns: the document, {'rosbag2_bagfile_information': {...}}
    """
    total = sum(counts.get(name, 0) for name, _, _ in topics)
    start = int(start_ns) if start_ns is not None else 0
    duration = max(0, int(end_ns) - start) if start_ns is not None else 0
    return {'rosbag2_bagfile_information': {
        'version': VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': type_name,
                                'serialization_format': MESSAGE_ENCODING,
                                'offered_qos_profiles': list(qos),
                                'type_description_hash': type_hash(type_name)},
             'message_count': counts.get(name, 0)}
            for name, type_name, qos in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': total}],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()} or None,
        'ros_distro': 'jazzy',
    }}


def metadata_text(document):
    """
    Serialise a metadata document as YAML.

    :param document: as from :func:`bag_metadata`
    :returns: the text
    """
    stream = io.StringIO()
    yaml.safe_dump(document, stream, sort_keys=False, default_flow_style=False)
    return stream.getvalue()


def write_metadata_file(bag_dir, document):
    """
    Write ``metadata.yaml`` atomically (a reader never sees half a file).

    :param bag_dir: the bag directory
    :param document: as from :func:`bag_metadata`
    """
    path = pathlib.Path(bag_dir) / METADATA_FILE
    partial = path.with_name(METADATA_FILE + '.partial')
    partial.write_text(metadata_text(document), encoding='utf-8')
    partial.replace(path)
