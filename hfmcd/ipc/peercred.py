"""Who is on the other end of the control socket, and what they may do.

The kernel records the connecting process's pid, uid and gid on a Unix stream socket
(``SO_PEERCRED``, fixed at ``connect``; a client cannot forge it). The policy:

* WRITE (set parameters, mode, reset, stop): uid 0, or the uid the daemon runs as
  (the service user);
* READ (status, parameters): WRITE, or membership of the socket's group (primary or
  supplementary);
* NONE otherwise. The socket file is mode 0660 in that group, so such a peer cannot
  normally connect at all; this check is the second line, for a socket whose mode was
  widened by hand.

Supplementary groups come from ``/proc/<pid>/status`` (the process's real credentials);
where that is hidden (``ProtectProc=invisible`` in the unit) from the group database. A pid
reused between connect and lookup can only misreport READ, never WRITE (uid-based).
"""

from __future__ import annotations

import grp
import os
import pwd
import socket
import struct
from dataclasses import dataclass

from hfmcd.ipc.protocol import Privilege

_UCRED = struct.Struct("3i")  # struct ucred {pid_t pid; uid_t uid; gid_t gid;}


@dataclass(frozen=True, slots=True)
class Peer:
    pid: int
    uid: int
    gid: int
    privilege: Privilege

    def describe(self) -> str:
        return f"uid {self.uid} ({_user_name(self.uid)}), pid {self.pid}"


@dataclass(frozen=True, slots=True)
class AccessPolicy:
    write_uids: frozenset[int]
    read_gids: frozenset[int]

    @classmethod
    def for_daemon(cls, socket_gid: int) -> AccessPolicy:
        """Root and this process's effective uid write; members of ``socket_gid`` read."""
        return cls(frozenset({0, os.geteuid()}), frozenset({socket_gid}))

    def privilege(self, uid: int, gid: int, groups: frozenset[int] | None) -> Privilege:
        if uid in self.write_uids:
            return Privilege.WRITE
        if gid in self.read_gids or (groups is not None and groups & self.read_gids):
            return Privilege.READ
        return Privilege.NONE

    def needs_groups(self, uid: int, gid: int) -> bool:
        """Whether the supplementary groups could change the answer (saves a file read)."""
        return uid not in self.write_uids and gid not in self.read_gids

    def describe(self) -> str:
        users = ", ".join(f"{_user_name(u)}" for u in sorted(self.write_uids))
        groups = ", ".join(_group_name(g) for g in sorted(self.read_gids))
        return f"write: {users}; read: members of {groups}"


def peer_credentials(sock: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the process that connected ``sock`` (a Unix stream socket)."""
    pid, uid, gid = _UCRED.unpack(sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _UCRED.size))
    return pid, uid, gid


def parse_proc_groups(status_text: str) -> frozenset[int] | None:
    """Supplementary groups from the text of /proc/<pid>/status (its ``Groups:`` line)."""
    for line in status_text.splitlines():
        if line.startswith("Groups:"):
            return frozenset(int(g) for g in line[7:].split())
    return None


def peer_groups(pid: int, uid: int, gid: int, proc: str = "/proc") -> frozenset[int]:
    """Supplementary groups of process ``pid`` (with ``gid``); see the module docstring."""
    try:
        with open(f"{proc}/{pid}/status", encoding="ascii", errors="replace") as f:
            groups = parse_proc_groups(f.read())
        if groups is not None:
            return groups | {gid}
    except OSError:
        pass
    try:
        return frozenset(os.getgrouplist(pwd.getpwuid(uid).pw_name, gid))
    except (KeyError, OSError):
        return frozenset({gid})


def identify_peer(sock: socket.socket, policy: AccessPolicy) -> Peer:
    pid, uid, gid = peer_credentials(sock)
    groups = peer_groups(pid, uid, gid) if policy.needs_groups(uid, gid) else None
    return Peer(pid, uid, gid, policy.privilege(uid, gid, groups))


def resolve_group(group: str | int | None) -> int:
    """gid of a group name or number; this process's egid when None or the name is unknown
    (a development machine without the ``hfmcd`` group)."""
    if group is None:
        return os.getegid()
    if isinstance(group, int):
        return group
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        return os.getegid()


def _user_name(uid: int) -> str:
    try:
        return pwd.getpwuid(uid).pw_name
    except KeyError:
        return str(uid)


def _group_name(gid: int) -> str:
    try:
        return grp.getgrgid(gid).gr_name
    except KeyError:
        return str(gid)
