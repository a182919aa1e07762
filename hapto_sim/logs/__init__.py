"""Session logs as MCAP files: JSON messages with JSON Schemas, readable by Foxglove and ``mcap``.

* :class:`SessionLogWriter` writes a log (:mod:`hapto_sim.logs.writer`);
* :class:`LogStream` streams one back and :func:`read_log` reads it whole
  (:mod:`hapto_sim.logs.reader`), recovering everything up to a torn or damaged chunk;
* :mod:`hapto_sim.logs.keyframe` captures and restores the full MuJoCo state;
* :mod:`hapto_sim.logs.layout` is the layout of a task session's log (topics, rates);
* :mod:`hapto_sim.logs.export` converts logs to HDF5 (robomimic layout) and CSV, and old
  ``.hslog`` files to MCAP.

The format is described in ``docs/session-log.md``.
"""

from hapto_sim.logs.reader import (
    Event,
    KeyFrame,
    LogMessage,
    LogStream,
    SessionLog,
    TopicData,
    read_log,
)
from hapto_sim.logs.topics import Field, Topic
from hapto_sim.logs.writer import AUTO_META_KEYS, FORMAT_VERSION, SessionLogWriter

__all__ = [
    "AUTO_META_KEYS",
    "FORMAT_VERSION",
    "Event",
    "Field",
    "KeyFrame",
    "LogMessage",
    "LogStream",
    "SessionLog",
    "SessionLogWriter",
    "Topic",
    "TopicData",
    "read_log",
]
