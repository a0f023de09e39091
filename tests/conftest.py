"""Fixtures shared by the unit and integration tests."""

from __future__ import annotations

import socket

import pytest


@pytest.fixture
def systemd_socket(tmp_path):
    """A bound AF_UNIX datagram socket, as systemd's notify socket; yields (env value, sock)."""
    path = str(tmp_path / "notify")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.setblocking(False)
    yield path, s
    s.close()


def notify_messages(sock: socket.socket) -> list[str]:
    """Every datagram waiting on ``sock``, decoded."""
    out = []
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


@pytest.fixture
def received():
    """:func:`notify_messages`, for tests in any directory."""
    return notify_messages
