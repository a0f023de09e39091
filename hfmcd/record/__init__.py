"""Records: MCAP files of everything the daemon saw and did (DESIGN.md section 8).

* :class:`Recorder` (loop side, never blocks) and :class:`RecorderConfig`;
* :data:`CHANNELS`, the channels and their JSON schemas;
* :func:`open_record`, a reader that survives files cut off anywhere;
* :func:`tick_input_to_dict` / :func:`tick_input_from_dict`, the exact `/tick` codec;
* :func:`standard_metadata`, the ``hfmcd``, ``dbc``, ``params`` and ``core`` metadata
  records (the built core's fingerprint: :mod:`hfmcd.record.fingerprint`, imported on use
  so that the writer process does not load numpy).

The python-can plugin for ``.mcap`` (``can.Logger``, ``can.LogReader``, ``can_logger``,
``can_player``) is in :mod:`hfmcd.record.canio`. See docs/record.md.
"""

from hfmcd.record.channels import CHANNELS, ChannelSpec, can_frame_object
from hfmcd.record.codec import tick_input_from_dict, tick_input_to_dict
from hfmcd.record.config import RecorderConfig
from hfmcd.record.metadata import standard_metadata
from hfmcd.record.reader import RecordMessage, RecordReader, RecordSummary, open_record
from hfmcd.record.recorder import Recorder, RecorderStats

__all__ = [
    "CHANNELS",
    "ChannelSpec",
    "RecordMessage",
    "RecordReader",
    "RecordSummary",
    "Recorder",
    "RecorderConfig",
    "RecorderStats",
    "can_frame_object",
    "open_record",
    "standard_metadata",
    "tick_input_from_dict",
    "tick_input_to_dict",
]
