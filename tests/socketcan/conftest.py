"""SocketCAN tier: the kernel's CAN stack on vcan, with can-utils as independent peers.

Needs a ``vcan0`` interface (``HFMCD_VCAN`` names another) and can-utils (``candump``,
``cansend``); skipped, not failed, without them. Run where the host has no CAN with
``../shared/tools/vcan-vm -- .venv/bin/python -m pytest -q -m socketcan tests/socketcan``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from vcan_tools import HAVE_TOOLS, HAVE_VCAN, VCAN, Candump


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    skip = None
    if not HAVE_VCAN:
        skip = pytest.mark.skip(reason=f"no {VCAN} (run through vcan-vm on a host without CAN)")
    elif not HAVE_TOOLS:
        skip = pytest.mark.skip(reason="can-utils (candump, cansend) not installed")
    for item in items:
        if "socketcan" in str(item.fspath) and skip is not None:
            item.add_marker(skip)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Under ``scripts/vcan-tier`` (HFMCD_VCAN_TIER=1) a skipped test or none passed is a
    failure: the tier exists to run these tests, and green with nothing run would lie."""
    if not os.environ.get("HFMCD_VCAN_TIER") or exitstatus != 0:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    stats = reporter.stats if reporter is not None else {}
    if stats.get("skipped") or not stats.get("passed"):
        print(f"\nvcan-tier: {len(stats.get('passed', []))} passed, {len(stats.get('skipped', []))} skipped: "
              "a skip or an empty run fails this tier")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def candump() -> Iterator[Candump]:
    dump = Candump()
    try:
        dump.wait_ready()
        yield dump
    finally:
        dump.close()
