"""Every kind of bad parameter file is a ConfigError naming the file and what is wrong, so
``hfmcd run`` exits 78 (EX_CONFIG, which systemd does not restart on) and a rider profile
is refused with a message, never a traceback, a hang or megabytes of output."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from hfmcd.cli.main import EXIT_CONFIG, main
from hfmcd.errors import ConfigError
from hfmcd.params.schema import ParamSpec, Schema, When
from hfmcd.params.store import MAX_CONFIG_BYTES, MAX_PROBLEMS, ConfigProblems, load_config, load_profile

SCHEMA = Schema([
    ParamSpec("loop.rate_hz", float, 500.0, 20.0, 1000.0, "Hz", "loop rate", "loop", When.RESTART),
    ParamSpec("lateral.type", int, 1, 0, 2, "", "0 none, 1 force, 2 position", "lateral"),
])

# name -> (file content, what the message must say)
BAD_CONTENT = {
    "nul": (b"loop.rate_hz: 500\x00\n", r"line 1: not YAML text: character #x0000 is not allowed"),
    "long int value": (b"lateral.type: " + b"1" * 4400 + b"\n",
                       r"line 1: lateral.type = '1111.*\(4400 characters\).*cannot be read \(Exceeds the limit"),
    "long int key": (b"? " + b"1" * 4400 + b"\n: 1\n", r"line 1: key '1111.*is not a parameter name"),
    "deep list": (b"loop.rate_hz: " + b"[" * 5000 + b"]" * 5000 + b"\n", r"nested too deeply"),
    "deep mapping": (b"loop: " + b"{a: " * 5000 + b"}" * 5000 + b"\n", r"nested too deeply"),
    "bad date": (b"loop.rate_hz: 2026-13-45\n", r"loop.rate_hz = '2026-13-45'.*cannot be read \(month must be"),
    "too large": (b"# " + b"x" * MAX_CONFIG_BYTES + b"\n", rf"larger than {MAX_CONFIG_BYTES} bytes"),
    "not utf-8": (b"loop.rate_hz: 5\xff00\n", r"not UTF-8 text \(byte b'\\xff' at line 1\)"),
}


def call_with_timeout(fn, timeout_s: float = 10.0):
    """fn() in a thread: a hang fails the test instead of stopping the run. 10 s: each of
    these files is refused in well under a second; only a read that waits forever takes longer."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive(), f"still reading after {timeout_s} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


@pytest.mark.parametrize("kind", list(BAD_CONTENT))
def test_bad_content_is_a_config_error_naming_the_file(tmp_path, kind):
    content, message = BAD_CONTENT[kind]
    f = tmp_path / "hfmcd.yaml"
    f.write_bytes(content)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(f, SCHEMA)
    assert str(f) in str(info.value)
    assert len(str(info.value)) < 500, "the message must stay a line or two"


@pytest.mark.parametrize("kind", list(BAD_CONTENT))
def test_hfmcd_run_exits_78_on_every_bad_file(tmp_path, kind, capsys):
    f = tmp_path / "hfmcd.yaml"
    f.write_bytes(BAD_CONTENT[kind][0])
    assert main(["run", "--sim", "--no-record", "--config", str(f)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("hfmcd run: configuration error: ") and str(f) in err
    assert "Traceback" not in err


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "hfmcd.yaml"
    os.mkfifo(fifo)
    try:
        with pytest.raises(ConfigError, match=rf"cannot read configuration file {fifo}: a FIFO, not a regular file"):
            call_with_timeout(lambda: load_config(fifo, SCHEMA))
    finally:
        _release(fifo)


def _release(fifo: Path) -> None:
    """Free a reader blocked in open() on `fifo` (the unfixed code): a writer opens and closes."""
    try:
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:       # ENXIO: nobody has it open for reading, nothing to free
        pass


@pytest.mark.parametrize("device, kind", [("/dev/urandom", "a character device"), ("/dev/zero", "a character device")])
def test_a_device_is_refused_unread(device, kind):
    if not os.path.exists(device):
        pytest.skip(f"no {device} here")
    with pytest.raises(ConfigError, match=rf"cannot read configuration file {device}: {kind}, not a regular file"):
        call_with_timeout(lambda: load_config(device, SCHEMA))


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=rf"{tmp_path}: a directory, not a regular file"):
        load_config(tmp_path, SCHEMA)


def test_thousands_of_unknown_keys_give_the_first_few_and_a_count(tmp_path):
    n = 10_000
    f = tmp_path / "hfmcd.yaml"
    f.write_text("".join(f"key{i}: 1\n" for i in range(n)))
    with pytest.raises(ConfigProblems) as info:
        load_config(f, SCHEMA)
    err = info.value
    assert err.count == n and len(err.problems) == MAX_PROBLEMS
    text = str(err)
    assert text.startswith(f"{n} problems in {f}:\n  unknown parameter 'key0' in {f} line 1")
    assert text.endswith(f"\n  ... and {n - MAX_PROBLEMS} more")
    # MAX_PROBLEMS lines of the path and some 50 characters, not 10 000 lines
    assert len(text) < (MAX_PROBLEMS + 2) * (len(str(f)) + 50)


def test_a_rider_profile_with_a_nul_byte_is_a_config_error(tmp_path):
    (tmp_path / "anna.yaml").write_bytes(b"lateral:\n  type: 2\x00\n")
    with pytest.raises(ConfigError, match=r"anna.yaml line 2: not YAML text: character #x0000"):
        load_profile(tmp_path, "anna", SCHEMA)


def test_a_rider_profile_that_is_a_fifo_is_refused(tmp_path):
    os.mkfifo(tmp_path / "anna.yaml")
    with pytest.raises(ConfigError, match=r"anna.yaml: a FIFO, not a regular file"):
        try:
            call_with_timeout(lambda: load_profile(tmp_path, "anna", SCHEMA))
        finally:
            _release(tmp_path / "anna.yaml")
