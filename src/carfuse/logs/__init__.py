"""carfuse.logs: ROS 2 MCAP logs through a topic map (docs/contracts.md, "Signals", "Topic map").

Write simulated signals as a bag a real robot would record (:func:`write_bag`), read any
ROS 2 MCAP bag back into signals (:func:`read_signals`, :func:`read_signal_table`,
:func:`read_log` for a folder of split bags), and inspect a bag (:func:`bag_topics`,
:func:`read_metadata`, :func:`stamp_delays`).  Recorded logs: import CSV recordings
(:func:`import_csv_log`), repair their stamps (:func:`clean_signals`) and merge topics
of different rates onto one time base (:func:`resample_signals`, :func:`merge_events`).
All errors derive from :class:`LogError` (a ``ValueError``).
"""

from carfuse.logs.csv_import import (
    CANONICAL_UNITS,
    CsvImportError,
    ImportResult,
    ImportSpec,
    import_csv_log,
    import_inputs,
    parse_import_spec,
    read_csv_file,
)
from carfuse.logs.errors import (
    FieldNotFoundError,
    LogError,
    LogFormatError,
    LogWriteError,
    MessageTypeError,
    SignalError,
    TopicMapError,
    TopicNotFoundError,
)
from carfuse.logs.mcap_io import (
    LOG_RECORD,
    TOPIC_MAP_RECORD,
    bag_topics,
    read_metadata,
    read_signal_table,
    read_signals,
    write_bag,
)
from carfuse.logs.msgs import MOTOR_STATE_TYPE, motor_state_msg_text, msgdef_text
from carfuse.logs.signals import Signal, check_signal, make_signal
from carfuse.logs.timebase import (
    DEFAULT_POLICY,
    REPAIR_KEYS,
    CleanPolicy,
    TimebaseError,
    bag_files,
    clean_rows,
    clean_signals,
    common_span,
    find_gaps,
    find_still_segments,
    mark_gaps,
    merge_events,
    read_clean_log,
    read_log,
    resample_signals,
    stamp_delays,
    table_to_signals,
    uniform_segments,
)
from carfuse.logs.topicmap import SignalSpec, default_topic_map, parse_topic_map

__all__ = [
    "CANONICAL_UNITS",
    "DEFAULT_POLICY",
    "REPAIR_KEYS",
    "CleanPolicy",
    "CsvImportError",
    "ImportResult",
    "ImportSpec",
    "TimebaseError",
    "bag_files",
    "clean_rows",
    "clean_signals",
    "common_span",
    "find_gaps",
    "find_still_segments",
    "import_csv_log",
    "import_inputs",
    "merge_events",
    "parse_import_spec",
    "read_csv_file",
    "read_clean_log",
    "mark_gaps",
    "read_log",
    "resample_signals",
    "stamp_delays",
    "table_to_signals",
    "uniform_segments",
    "LOG_RECORD",
    "MOTOR_STATE_TYPE",
    "TOPIC_MAP_RECORD",
    "FieldNotFoundError",
    "LogError",
    "LogFormatError",
    "LogWriteError",
    "MessageTypeError",
    "Signal",
    "SignalError",
    "SignalSpec",
    "TopicMapError",
    "TopicNotFoundError",
    "bag_topics",
    "check_signal",
    "default_topic_map",
    "make_signal",
    "motor_state_msg_text",
    "msgdef_text",
    "parse_topic_map",
    "read_metadata",
    "read_signal_table",
    "read_signals",
    "write_bag",
]
