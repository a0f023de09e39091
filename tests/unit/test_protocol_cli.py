"""`hfmcd dbc check` and `hfmcd dbc load` through the real entry point."""

from __future__ import annotations

from pathlib import Path

from hfmcd.cli.main import main
from hfmcd.protocol import bus_load

DBC = Path(__file__).resolve().parents[2] / "dbc" / "hfmc.dbc"


def test_check_lists_every_message_with_period_and_size(capsys):
    assert main(["dbc", "check", "--dbc", str(DBC)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1].startswith("OK: 11 messages")
    line = next(ln for ln in out.splitlines() if " IMU_Data " in ln)
    assert line.startswith("0x1A0") and " loop rate   8  yes " in line
    line = next(ln for ln in out.splitlines() if " MotorHealth_R " in ln)
    assert " 100 ms   7  yes " in line


def test_load_500_hz_fits_and_1_khz_does_not(capsys):
    assert main(["dbc", "load", "--rate", "500", "--bitrate", "1000000"]) == 0
    out = capsys.readouterr().out
    ok = bus_load(None, 500, 1_000_000)
    assert f"8 frames, {ok.period_bits} bits" in out and f"{100 * ok.load:.1f} %" in out
    assert out.rstrip().endswith("fits")
    assert main(["dbc", "load", "--rate", "1000", "--bitrate", "1000000"]) == 1
    out = capsys.readouterr().out
    assert "DOES NOT FIT" in out
    assert f"maximum loop rate at 1000000 bit/s: {ok.max_rate_hz:.0f} Hz" in out


def test_missing_or_broken_dbc_is_one_line_naming_the_file(tmp_path, capsys):
    assert main(["dbc", "check", "--dbc", str(tmp_path / "gone.dbc")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "gone.dbc" in err
    bad = tmp_path / "broken.dbc"
    bad.write_text(DBC.read_text().replace("BO_ 416 IMU_Data: 8 IMU", "BO_ 416 IMU_Data 8 IMU"))
    assert main(["dbc", "load", "--rate", "500", "--bitrate", "1000000", "--dbc", str(bad)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "broken.dbc" in err
