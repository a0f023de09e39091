"""python-can plugin for ``.mcap``: ``can.Logger``, ``can.LogReader``, ``can_logger`` and
``can_player`` read and write hfmcd records.

python-can finds file formats through entry points (``can/io/logger.py`` and
``can/io/player.py`` read the groups ``can.io.message_writer`` and
``can.io.message_reader``; the entry point's name is the suffix, dot included). In
pyproject.toml::

    [project.entry-points."can.io.message_writer"]
    ".mcap" = "hfmcd.record.canio:McapCanWriter"

    [project.entry-points."can.io.message_reader"]
    ".mcap" = "hfmcd.record.canio:McapCanReader"

Frames use the `/can/rx` and `/can/tx` channels of the daemon's records (same schema), so
``can_player`` replays the daemon's own records and the daemon's tools read a
``can_logger`` file. A received frame (``is_rx``) goes to `/can/rx`, a sent one to
`/can/tx`. Times: python-can's ``timestamp`` (float s) is written as log time in integer ns
(:func:`seconds_to_ns`) and read back as the nearest float (:func:`ns_to_seconds`). The writer is an ordinary
in-process MCAP writer (a logging tool has no control loop to protect); the reader is the
crash-tolerant :class:`~hfmcd.record.reader.RecordReader`, so a ``can_logger`` killed
mid-run still plays back every complete chunk. ``SizedRotatingLogger`` (``can_logger
--file_size``) accepts only its own fixed list of formats, so it cannot rotate ``.mcap``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from typing import IO, Any

import can
from can.io.generic import BinaryIOMessageReader, BinaryIOMessageWriter

from hfmcd.record.channels import CAN_RX, CAN_TX, can_frame_object
from hfmcd.record.codec import encode_plain_json
from hfmcd.record.config import KIB
from hfmcd.record.mcapfile import McapFile
from hfmcd.record.metadata import standard_metadata
from hfmcd.record.reader import RecordReader

PLUGIN_CHUNK_SIZE = 64 * KIB


def seconds_to_ns(timestamp: float) -> int:
    """python-can's float seconds to the nearest integer ns.

    ``round(timestamp * 1e9)`` would not do: near 1.7e9 s (a wall-clock time) the product's
    ulp is 256 ns. Splitting off the whole seconds first keeps the fraction exact.
    """
    seconds = math.floor(timestamp)
    return seconds * 1_000_000_000 + round((timestamp - seconds) * 1e9)


def ns_to_seconds(t_ns: int) -> float:
    """Integer ns to float seconds, the nearest double (so a python-can timestamp written
    with :func:`seconds_to_ns` reads back as the very same float whenever its ulp exceeds
    1 ns, as wall-clock times' do, and within 1 ns otherwise)."""
    seconds, ns = divmod(t_ns, 1_000_000_000)
    return seconds + ns / 1e9


def frame_from_message(msg: can.Message) -> dict[str, Any]:
    """The `/can/*` frame dict (before :func:`can_frame_object`) of a python-can Message."""
    frame: dict[str, Any] = {
        "arbitration_id": msg.arbitration_id,
        "data": bytes(msg.data),
        "dlc": msg.dlc,
        "is_error": msg.is_error_frame,
        "is_extended_id": msg.is_extended_id,
        "is_remote": msg.is_remote_frame,
        "is_fd": msg.is_fd,
    }
    if msg.is_fd:
        frame["bitrate_switch"] = msg.bitrate_switch
        frame["error_state_indicator"] = msg.error_state_indicator
    if msg.channel is not None:
        frame["channel"] = msg.channel
    return frame


def message_from_json(topic: str, t_ns: int, obj: dict[str, Any]) -> can.Message:
    """A python-can Message from a `/can/*` JSON object."""
    return can.Message(
        timestamp=ns_to_seconds(t_ns),
        arbitration_id=obj["arbitration_id"],
        data=bytes.fromhex(obj["data"]),
        dlc=obj["dlc"],
        is_error_frame=obj["is_error"],
        is_extended_id=obj.get("is_extended_id", False),
        is_remote_frame=obj.get("is_remote", False),
        is_fd=obj.get("is_fd", False),
        bitrate_switch=obj.get("bitrate_switch", False),
        error_state_indicator=obj.get("error_state_indicator", False),
        channel=obj.get("channel"),
        is_rx=topic == CAN_RX,
        check=False,
    )


class McapCanWriter(BinaryIOMessageWriter):
    """Writes python-can Messages to an hfmcd record (``.mcap``).

    `file`: a path or a binary stream. `compression` "zstd" (default), "lz4" or "none";
    `chunk_size` in bytes. An existing file is overwritten (as by python-can's own
    writers); ``append=True`` is refused
    (an MCAP file cannot be appended to). Other keyword arguments are ignored, as
    python-can's writers do (``can_logger`` passes its bus options along).
    """

    def __init__(
        self,
        file: str | os.PathLike[str] | IO[bytes],
        append: bool = False,
        *,
        compression: str = "zstd",
        chunk_size: int = PLUGIN_CHUNK_SIZE,
        **kwargs: Any,
    ) -> None:
        if append:
            raise ValueError(f"{file}: an .mcap record cannot be appended to; write a new file")
        meta = standard_metadata()
        meta["hfmcd"]["writer"] = "hfmcd.record.canio.McapCanWriter (python-can)"
        super().__init__(file, mode="wb")
        try:
            self._mcap = McapFile(self.file, metadata=meta, chunk_size=chunk_size, compression=compression)
        except BaseException:
            self.file.close()
            raise
        self._stopped = False

    def on_message_received(self, msg: can.Message) -> None:
        t_ns = seconds_to_ns(msg.timestamp)
        topic = CAN_RX if msg.is_rx else CAN_TX
        self._mcap.add(topic, t_ns, encode_plain_json(can_frame_object(t_ns, frame_from_message(msg))))

    def stop(self) -> None:
        """Finish the file (last chunk, summary, footer) and close it."""
        if self._stopped:
            return
        self._stopped = True
        try:
            self._mcap.finish()
        finally:
            self.file.close()


class McapCanReader(BinaryIOMessageReader):
    """Reads the frames of `/can/rx` and `/can/tx` of a record as python-can Messages, in
    file order; a file cut off by a crash yields every complete chunk."""

    def __init__(self, file: str | os.PathLike[str] | IO[bytes], **kwargs: Any) -> None:
        super().__init__(file, mode="rb")
        try:
            self._reader = RecordReader(self.file)
        except BaseException:
            self.stop()        # closes the file python-can opened for a path: a refusal leaks nothing
            raise

    def __iter__(self) -> Iterator[can.Message]:
        for rec in self._reader.messages((CAN_RX, CAN_TX)):
            yield message_from_json(rec.topic, rec.t_ns, rec.data)

    @property
    def truncated(self) -> bool:
        """The file was cut off (known once iteration has ended)."""
        return self._reader.truncated
