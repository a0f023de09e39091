"""One MCAP file of an hfmcd record: the layout every writer of this package shares.

A file is: magic, header, the metadata records, then chunks (each holding messages, the
first also every schema and channel of :data:`~hfmcd.record.channels.CHANNELS`), then on a
clean finish an end-of-record metadata record, the summary and the footer. Chunks carry a
CRC of their content, so a reader can tell a damaged chunk from a good one.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from typing import IO

from mcap.writer import CompressionType, IndexType, Writer

from hfmcd import __version__
from hfmcd.record.channels import CHANNELS, MESSAGE_ENCODING, SCHEMA_ENCODING

COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
LIBRARY = f"hfmcd/{__version__}"
MAX_LOG_TIME = 2**64 - 1


class McapFile:
    """Writes one record file.

    ``McapFile(path_or_stream, metadata=..., chunk_size=..., compression=...)`` opens a path
    exclusively (an existing file is never overwritten: FileExistsError) or writes to a
    binary stream, writes the header and `metadata`, and registers every channel. OSError
    from the file passes through; the caller decides what a failed file means. A path whose
    header cannot be written (a full disk) is removed again before the error is raised, so
    a failed start never leaves an empty or header-only file behind.
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        metadata: Mapping[str, Mapping[str, str]],
        chunk_size: int,
        compression: str = "zstd",
    ) -> None:
        if isinstance(output, (str, os.PathLike)):
            self.path: str | None = os.fspath(output)
            self._file: IO[bytes] = open(self.path, "xb")  # noqa: SIM115 - closed in finish/abandon
            self._owns_file = True
        else:
            self.path = None
            self._file = output
            self._owns_file = False
        try:
            self._writer = Writer(
                self._file,
                chunk_size=chunk_size,
                compression=COMPRESSIONS[compression],
                index_types=IndexType.ALL,
                enable_crcs=True,
            )
            self._writer.start(profile="", library=LIBRARY)
            for name, data in metadata.items():
                self._writer.add_metadata(name, dict(data))
            self._channel_ids: dict[str, int] = {}
            schema_ids: dict[str, int] = {}
            for spec in CHANNELS.values():
                if spec.schema_name not in schema_ids:
                    schema_ids[spec.schema_name] = self._writer.register_schema(
                        spec.schema_name, SCHEMA_ENCODING, spec.schema_bytes()
                    )
                self._channel_ids[spec.topic] = self._writer.register_channel(
                    spec.topic, MESSAGE_ENCODING, schema_ids[spec.schema_name]
                )
            self._file.flush()
        except BaseException:
            self.abandon()
            if self.path is not None:
                _remove(self.path)
            raise
        self.start_bytes = self._file.tell()   # header, metadata, schemas: before any chunk
        self.messages = 0
        self.unflushed = 0

    def add(self, topic: str, t_ns: int, data: bytes) -> None:
        """Add one JSON message. `t_ns` (log and publish time) must be an int in [0, 2**64).

        Raises KeyError for an unknown topic and ValueError for a bad time before anything is
        written, so a refused message never corrupts the chunk being built.
        """
        channel_id = self._channel_ids[topic]
        if type(t_ns) is not int or not 0 <= t_ns <= MAX_LOG_TIME:
            raise ValueError(f"t_ns = {t_ns!r}: must be an int in [0, 2**64)")
        self._writer.add_message(channel_id, t_ns, data, t_ns)
        self.messages += 1
        self.unflushed += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (no fsync)."""
        self._writer.flush()
        self.unflushed = 0

    def tell(self) -> int:
        """Bytes written to the file so far (the open chunk is not counted)."""
        return self._file.tell()

    def fileno(self) -> int:
        return self._file.fileno()

    def finish(self, end_metadata: Mapping[str, str] | None = None) -> int:
        """Write the last chunk, `end_metadata` (as "record_end"), summary and footer; close
        a file this object opened. Returns the file's size in bytes."""
        if end_metadata is not None:
            self._writer.add_metadata("record_end", dict(end_metadata))
        self._writer.finish()
        self._file.flush()
        size = self._file.tell()
        if self._owns_file:
            self._file.close()
        return size

    def abandon(self) -> None:
        """Close without finishing (after a write error): what reached the file stays
        (see :meth:`holds_chunks` to tell whether that is worth keeping)."""
        if not self._owns_file:
            return
        try:
            self._file.close()
        except (OSError, ValueError):
            # Closing flushes the buffer, which fails again on a full disk; the fd is
            # released all the same.
            raw = getattr(self._file, "raw", None)
            if isinstance(raw, io.FileIO) and not raw.closed:
                raw.close()

    def holds_chunks(self) -> bool:
        """Whether anything past the header reached the file (call after closing it):
        False for a file that failed before its first chunk, which holds no record."""
        if self.path is None:
            return True
        try:
            return os.stat(self.path).st_size > self.start_bytes
        except OSError:
            return False


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass        # never created, or already gone: nothing is left behind either way
