"""MCAP bags in rosbag2 layout: the only module that reads or writes bags.

A bag is a directory ``<path>/`` holding ``<name>_0.mcap``, ``<name>_1.mcap``, ... and a
``metadata.yaml`` in the rosbag2 (Jazzy, metadata version 9) format, so that real rosbag2,
``rosbags`` and the ``mcap`` tools can read what we write.

MCAP files use the ``ros2`` profile: one schema per message type (encoding ``ros2msg``, the
full concatenated ``.msg`` definition), channels with message encoding ``cdr`` and the
``offered_qos_profiles`` / ``topic_type_hash`` channel metadata rosbag2 writes.

Public API
----------
``BagWriter(path, mode="w"|"a", ...)``  ``add_topic``, ``write``, ``flush``, ``new_file``
                                         (alias ``split``), ``close``; context manager.
``BagReader(path, ...)``                 ``raw_messages()`` / ``__iter__`` yield
                                         ``RawMessage(topic, msgtype, log_time_ns, data)``;
                                         ``messages()`` yields ``Message(topic, msgtype,
                                         log_time_ns, msg)``; both in log-time order across
                                         files, with topic / time filters.
``info(path) -> BagInfo``                summary (files, topics, counts, times, episodes,
                                         complete/incomplete).
``repair(path) -> RepairReport``         rebuild a readable bag from a killed/truncated one.
``iter_transitions`` / ``read_transitions`` / ``read_episode_events``
                                         THE way to read demonstrations out of bags
                                         (Transition records / numpy columns).

The console entries ``bag_info`` / ``bag_repair`` are :mod:`mce_irl_ros.cli.bag_tools`.

Modules: ``errors`` (exceptions), ``format`` (constants, QoS, metadata.yaml), ``msgtypes``
(type names, .msg definitions, hashes, class import), ``cdr`` (exact CDR length, rclpy-free
(de)serialisation), ``safe_open`` (regular files only), ``mcap_file`` (one MCAP file being
written), ``writer`` (BagWriter),
``scan`` (walking one MCAP file's records), ``reader`` (BagReader), ``info``, ``repair``,
``transitions`` (the demonstration-reading API).

Crash safety: ``metadata.yaml`` is written (atomically) when the bag is opened, marked
``incomplete`` in ``custom_data``, rewritten on every periodic flush and at ``close()``.
Chunks are small (256 KiB) and also closed every ``flush_interval_s`` seconds, so after a
SIGKILL everything but the last second is in complete, CRC-checked chunks. Schemas and
channels are additionally written as top-level records before any chunk that uses them, so a
damaged chunk never hides the channel definitions other chunks need.

Messages are (de)serialised without rclpy (rosbags' CDR codec, exact CDR length: strict
readers such as rosbags reject the longer buffers rclpy's ``serialize_message`` returns);
``cdr_trimmer`` cuts such rclpy buffers (the recorder's raw subscriptions) to their exact length.

Hostile files (docs/security.md): nothing here unpickles or evaluates data; metadata.yaml is
read only if it is a regular file of at most 1 MiB, with ``yaml.SafeLoader`` refusing anchors
and aliases, and its custom_data must be short scalars; only regular files are opened
(``safe_open``: FIFOs, devices and symlink loops refused, naming the path); unlisted copies of
listed files are skipped; message types are only imported when they look like ``pkg/msg/Type``.
"""

from mce_irl_ros.io.bag.cdr import cdr_trimmer, deserializer_for, serializer_for
from mce_irl_ros.io.bag.errors import (
    BagCorruptError,
    BagError,
    BagExistsError,
    BagFileMissingError,
    BagFormatError,
    BagMetadataError,
    BagNotFoundError,
    BagTruncatedError,
    BagWarning,
    MessageDefinitionError,
    MessageTooLargeError,
    UnknownMessageTypeError,
)
from mce_irl_ros.io.bag.format import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_MAX_CHUNK_SIZE,
    DEFAULT_MAX_MESSAGE_SIZE,
    METADATA_FILE,
    METADATA_VERSION,
    REPAIRED_KEY,
    ROS_DISTRO,
    STATUS_KEY,
    WRITER_KEY,
)
from mce_irl_ros.io.bag.info import EPISODE_EVENT_TYPE, BagInfo, FileInfo, format_info, info
from mce_irl_ros.io.bag.msgtypes import message_definition, normalize_type, type_description_hash
from mce_irl_ros.io.bag.reader import BagReader, Message, RawMessage, TopicInfo
from mce_irl_ros.io.bag.repair import FileRepair, RepairReport, repair
from mce_irl_ros.io.bag.safe_open import NotRegularFileError
from mce_irl_ros.io.bag.transitions import (
    TRANSITION_TYPE,
    BagReadReport,
    EpisodeEventColumns,
    NoTransitionsError,
    NoTransitionTopicError,
    TransitionColumns,
    TransitionRecord,
    iter_messages,
    iter_transitions,
    read_episode_events,
    read_transitions,
    select_topics,
)
from mce_irl_ros.io.bag.writer import BagWriter

__all__ = [
    "DEFAULT_MAX_MESSAGE_SIZE",
    "DEFAULT_MAX_CHUNK_SIZE",
    "DEFAULT_CHUNK_SIZE",
    "METADATA_FILE",
    "METADATA_VERSION",
    "ROS_DISTRO",
    "STATUS_KEY",
    "WRITER_KEY",
    "REPAIRED_KEY",
    "EPISODE_EVENT_TYPE",
    "TRANSITION_TYPE",
    "NoTransitionTopicError",
    "NoTransitionsError",
    "NotRegularFileError",
    "TransitionRecord",
    "BagReadReport",
    "TransitionColumns",
    "EpisodeEventColumns",
    "select_topics",
    "iter_messages",
    "iter_transitions",
    "read_transitions",
    "read_episode_events",
    "BagError",
    "BagNotFoundError",
    "BagExistsError",
    "BagMetadataError",
    "BagFormatError",
    "BagTruncatedError",
    "BagCorruptError",
    "BagFileMissingError",
    "UnknownMessageTypeError",
    "MessageDefinitionError",
    "MessageTooLargeError",
    "BagWarning",
    "BagWriter",
    "cdr_trimmer",
    "serializer_for",
    "deserializer_for",
    "BagReader",
    "RawMessage",
    "Message",
    "TopicInfo",
    "FileInfo",
    "BagInfo",
    "FileRepair",
    "RepairReport",
    "info",
    "format_info",
    "repair",
    "message_definition",
    "type_description_hash",
    "normalize_type",
]
