"""Peer credentials and the access policy (the real second user is in
tests/integration/test_ipc_users.py)."""

from __future__ import annotations

import grp
import os
import socket

import pytest

from hfmcd.ipc.peercred import (
    AccessPolicy, Peer, identify_peer, parse_proc_groups, peer_credentials, peer_groups, resolve_group,
)
from hfmcd.ipc.protocol import Privilege

POLICY = AccessPolicy(write_uids=frozenset({0, 990}), read_gids=frozenset({991}))


@pytest.mark.parametrize("uid, gid, groups, expected", [
    (0, 0, None, Privilege.WRITE),                        # root
    (990, 990, None, Privilege.WRITE),                    # the service user
    (1000, 991, None, Privilege.READ),                    # primary group is the socket's
    (1000, 1000, frozenset({27, 991}), Privilege.READ),   # supplementary member
    (1000, 1000, frozenset({27}), Privilege.NONE),
    (1000, 1000, None, Privilege.NONE),                   # groups unknown: not a member
    (65534, 991, frozenset(), Privilege.READ),            # a READ gid never grants WRITE
])
def test_policy(uid, gid, groups, expected):
    assert POLICY.privilege(uid, gid, groups) is expected


def test_groups_are_looked_up_only_when_they_can_change_the_answer():
    assert not POLICY.needs_groups(0, 5)
    assert not POLICY.needs_groups(1000, 991)
    assert POLICY.needs_groups(1000, 1000)


def test_for_daemon_lets_root_and_this_process_write():
    p = AccessPolicy.for_daemon(1234)
    assert p.write_uids == {0, os.geteuid()} and p.read_gids == {1234}


def test_parse_proc_groups():
    text = "Name:\tbash\nUid:\t1000\t1000\t1000\t1000\nGroups:\t4 24 27 1000 \nNgid:\t0\n"
    assert parse_proc_groups(text) == {4, 24, 27, 1000}
    assert parse_proc_groups("Groups:\t\n") == frozenset()
    assert parse_proc_groups("Name:\tx\n") is None


def test_credentials_of_a_real_connection_are_our_own():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    with a, b:
        assert peer_credentials(a) == (os.getpid(), os.getuid(), os.getgid())
        peer = identify_peer(a, AccessPolicy(frozenset(), frozenset({os.getgid()})))
        assert peer == Peer(os.getpid(), os.getuid(), os.getgid(), Privilege.READ)


def test_groups_of_a_live_process_from_proc():
    assert peer_groups(os.getpid(), os.getuid(), os.getgid()) == frozenset(os.getgroups()) | {os.getgid()}


def test_groups_fall_back_to_the_group_database_when_proc_is_hidden(tmp_path):
    """ProtectProc=invisible hides other users' /proc entries from the service."""
    expected = frozenset(os.getgrouplist("root", 0))
    assert peer_groups(os.getpid(), 0, 0, proc=str(tmp_path)) == expected


def test_groups_of_an_unknown_uid_are_its_gid_alone(tmp_path):
    assert peer_groups(1, 4_000_000, 77, proc=str(tmp_path)) == {77}


def test_resolve_group():
    assert resolve_group(0) == 0
    assert resolve_group("root") == grp.getgrnam("root").gr_gid
    assert resolve_group(None) == os.getegid()
    assert resolve_group("no-such-group-hfmcd-test") == os.getegid()
