"""Demonstrations from the user's own bags: bags recorded by any tool, in standard ROS message
types, turned into the project's transitions by a *source spec* (issue #32).

``read_source(spec, bags) -> SourceResult(columns, report)`` returns
:class:`mce_irl_ros.io.bag.TransitionColumns` (what the learners, the tabular pipeline and
AIRL already take) and a :class:`SourceReport` (episodes, lengths, gaps, skips, NaN / inf,
unpaired ticks, value ranges, states outside the grid). The project's own Transition bags are
the built-in spec ``builtin:transition`` (read by :func:`mce_irl_ros.io.bag.read_transitions`).

Modules: ``spec`` (the spec dataclasses and YAML loader, SpecError / SourceError), ``fields``
(field paths checked against the bag's stored definitions, aliases, JointState by name),
``foreign`` (any rosbag2 MCAP / SQLite3 or ROS 1 bag through rosbags, read-only, streaming;
:func:`foreign_bag_info`), ``timing`` (clocks, ticks, pairing), ``episodes`` (cutting by gap,
marker, bag, windows), ``cdr_fields`` (the spec's fields read straight from the raw CDR
bytes), ``reader`` (:class:`SourceStream`: the episodes as they are cut; :func:`read_source`,
:func:`source_report`: the report alone, memory flat in the bags' length), ``records``
(:func:`iter_source`: a source as the TransitionRecords the learner iterates, streamed),
``report`` (the report, its table and the skip policy), ``tabular`` (grid, action
discretisation, T estimated from the data).
"""
from mce_irl_ros.io.sources.foreign import ForeignBag, foreign_bag_info, storage_of
from mce_irl_ros.io.sources.reader import SourceResult, SourceStream, read_source, source_report
from mce_irl_ros.io.sources.records import is_builtin, iter_source
from mce_irl_ros.io.sources.report import (
    BagSourceReport,
    SourceReport,
    TopicStats,
    format_report,
)
from mce_irl_ros.io.sources.spec import (
    TRANSITION_SPEC,
    FieldEntry,
    SourceError,
    SourceSpec,
    SpecError,
    load_spec,
    spec_from_dict,
)

__all__ = [
    "read_source", "source_report", "SourceStream", "iter_source", "is_builtin", "SourceResult",
    "SourceReport", "BagSourceReport", "TopicStats",
    "format_report", "load_spec", "spec_from_dict", "SourceSpec", "FieldEntry",
    "TRANSITION_SPEC", "SpecError", "SourceError", "ForeignBag", "foreign_bag_info",
    "storage_of",
]
