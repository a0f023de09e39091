"""The systemd units pass `systemd-analyze verify` (skipped where it is missing) and keep
the directives the daemon depends on; the sysusers file passes `systemd-sysusers --dry-run`.

verify checks that ExecStart's binary exists, so it runs against a scratch root holding
this machine's unit library, a stub /opt/hfmcd/bin/hfmcd and ip: the units are checked as they
would be once installed. Any output (systemd prints unknown keys as warnings but still
exits 0) counts as a failure.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from hfmcd.cli.main import EXIT_CONFIG
from hfmcd.ipc.protocol import DEFAULT_SOCKET_PATH
from hfmcd.params.store import DEFAULT_CONFIG_PATH

UNITS = Path(__file__).resolve().parents[2] / "systemd"
SERVICE = UNITS / "hfmcd.service"


def directives(path: Path) -> dict[str, list[str]]:
    """KEY -> every value it is given (a unit may repeat a key), ignoring sections."""
    out: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


@pytest.fixture(scope="module")
def scratch_root(tmp_path_factory):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    system = Path("/usr/lib/systemd/system")
    if not (system / "sysinit.target").exists():
        pytest.skip("this machine has no systemd unit library to verify against")
    root = tmp_path_factory.mktemp("root")
    shutil.copytree(system, root / "usr/lib/systemd/system", symlinks=True)
    for binary in ("opt/hfmcd/bin/hfmcd", "usr/sbin/ip"):
        stub = root / binary
        stub.parent.mkdir(parents=True, exist_ok=True)
        stub.write_text("#!/bin/sh\n")
        stub.chmod(0o755)
    (root / "sbin").symlink_to("usr/sbin")
    units = root / "etc/systemd/system"
    units.mkdir(parents=True)
    for f in UNITS.glob("*.service"):
        shutil.copy(f, units)
    return root


@pytest.mark.parametrize("unit", ["hfmcd.service", "hfmcd-can@can0.service"])
def test_systemd_analyze_verify_passes_without_a_word(scratch_root, unit):
    r = subprocess.run(["systemd-analyze", "verify", f"--root={scratch_root}", f"/etc/systemd/system/{unit}"],
                       capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stdout + r.stderr) == (0, "")


def test_verify_would_catch_a_mistake(scratch_root):
    """The check above can fail: an unknown key is reported."""
    bad = scratch_root / "etc/systemd/system/hfmcd-bad.service"
    bad.write_text(SERVICE.read_text().replace("[Service]\n", "[Service]\nRestrictAdressFamilies=AF_CAN\n"))
    r = subprocess.run(["systemd-analyze", "verify", f"--root={scratch_root}", "/etc/systemd/system/hfmcd-bad.service"],
                       capture_output=True, text=True, timeout=60)
    assert "Unknown key 'RestrictAdressFamilies'" in r.stderr
    bad.unlink()


def test_sysusers_file_creates_the_hfmcd_user(tmp_path):
    if shutil.which("systemd-sysusers") is None:
        pytest.skip("systemd-sysusers is not installed")
    (tmp_path / "etc").mkdir()
    r = subprocess.run(["systemd-sysusers", "--dry-run", f"--root={tmp_path}", str(UNITS / "hfmcd-sysusers.conf")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "Creating group 'hfmcd'" in r.stdout + r.stderr and "Creating user 'hfmcd'" in r.stdout + r.stderr


def test_service_keeps_what_the_daemon_depends_on():
    d = directives(SERVICE)
    one = {k: v[-1] for k, v in d.items()}
    assert one["Type"] == "notify" and one["NotifyAccess"] == "main"
    assert one["Restart"] == "on-failure" and one["RestartPreventExitStatus"] == str(EXIT_CONFIG)
    assert "WatchdogSec" in one
    assert set(one["RestrictAddressFamilies"].split()) == {"AF_CAN", "AF_UNIX", "AF_NETLINK"}
    assert set(one["AmbientCapabilities"].split()) == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    assert set(one["CapabilityBoundingSet"].split()) == {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    assert "LimitRTPRIO" in one and one["LimitMEMLOCK"] == "infinity"
    assert (one["User"], one["Group"]) == ("hfmcd", "hfmcd")
    for key in ("RuntimeDirectory", "StateDirectory", "LogsDirectory", "ConfigurationDirectory"):
        assert one[key] == "hfmcd"
    # each of these would break the daemon: SCHED_FIFO, can0, /dev/cpu_dma_latency
    for key in ("RestrictRealtime", "PrivateNetwork", "PrivateDevices"):
        assert one.get(key, "no") == "no"
    assert "/dev/cpu_dma_latency rw" in d["DeviceAllow"]
    argv = one["ExecStart"].split()
    assert argv[:2] == ["/opt/hfmcd/bin/hfmcd", "run"]
    assert argv[argv.index("--socket") + 1] == DEFAULT_SOCKET_PATH
    assert argv[argv.index("--config") + 1] == DEFAULT_CONFIG_PATH
    assert DEFAULT_SOCKET_PATH.startswith("/run/" + one["RuntimeDirectory"] + "/")


def test_can0_comes_up_at_1_mbit_with_automatic_restart():
    net = directives(UNITS / "80-hfmcd-can0.network")
    assert net["Name"] == ["can0"] and net["BitRate"] == ["1M"] and net["RestartSec"] == ["100ms"]
    oneshot = directives(UNITS / "hfmcd-can@.service")
    assert oneshot["Environment"] == ["BITRATE=1000000 RESTART_MS=100"]
    assert any("bitrate ${BITRATE} restart-ms ${RESTART_MS}" in c for c in oneshot["ExecStart"])


def test_the_installed_configuration_template_loads_and_keeps_the_defaults():
    # systemd/hfmcd.yaml is what the README installs as /etc/hfmcd/hfmcd.yaml: it must load
    # without a refusal, and the values it writes out must be the defaults (the template
    # shows where a chair's values go; it must not quietly change one)
    from hfmcd.params.store import load_config
    from hfmcd.params.tunables import TUNABLES
    params = load_config(UNITS / "hfmcd.yaml", TUNABLES)
    assert params == TUNABLES.defaults()
