"""The record reader closes what it opens, also when it refuses a file; and the DBC parser
is not confused by a warning that is not about the DBC (say, the ResourceWarning of a file
left for the collector)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import cantools
import pytest

from hfmcd.errors import ProtocolError, RecordError
from hfmcd.protocol.dbcfile import packaged_dbc_text, parse_dbc
from hfmcd.record.reader import MAGIC, open_record


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("content", [b"", b"not mcap at all", MAGIC + b"\x05" + b"\x00" * 8])
def test_a_refused_file_is_closed(tmp_path: Path, content: bytes) -> None:
    f = tmp_path / "bad.mcap"
    f.write_bytes(content)
    before = open_fds()
    refusals = []
    for _ in range(50):
        with pytest.raises(RecordError) as info:
            open_record(f)
        refusals.append(info.value)     # kept, as a tool listing bad files keeps its errors
    # exact: each refusal closes its file before raising (its traceback holds the reader
    # until the error is dropped); nothing else here opens a file
    assert open_fds() == before
    assert all(str(f) in str(e) for e in refusals)


def _load_string_that_also_warns(category: type[Warning], message: str):
    real = cantools.database.load_string

    def load_string(*args, **kwargs):
        warnings.warn(message, category, stacklevel=1)
        return real(*args, **kwargs)

    return load_string


def test_an_unrelated_resource_warning_is_not_a_dbc_error(monkeypatch) -> None:
    monkeypatch.setattr(cantools.database, "load_string",
                        _load_string_that_also_warns(ResourceWarning, "unclosed file <_io.BufferedReader name=3>"))
    with pytest.warns(ResourceWarning, match="unclosed file"):   # passed on, not swallowed
        source = parse_dbc(packaged_dbc_text(), "hfmc.dbc")
    assert source.database.messages


def test_a_warning_from_cantools_about_the_dbc_is_still_an_error(monkeypatch) -> None:
    monkeypatch.setattr(cantools.database, "load_string",
                        _load_string_that_also_warns(UserWarning, "signal overlaps another"))
    with pytest.raises(ProtocolError, match=r"^hfmc.dbc: cantools warns: signal overlaps another$"):
        parse_dbc(packaged_dbc_text(), "hfmc.dbc")


def test_the_python_can_reader_closes_a_refused_file(tmp_path: Path) -> None:
    from hfmcd.record.canio import McapCanReader

    f = tmp_path / "bad.mcap"
    f.write_bytes(b"not mcap at all")
    before = open_fds()
    refusals = []
    for _ in range(20):
        with pytest.raises(RecordError) as info:
            McapCanReader(f)
        refusals.append(info.value)
    assert open_fds() == before       # exact, as above
