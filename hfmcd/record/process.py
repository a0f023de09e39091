"""The record writer process as the recorder starts, feeds and ends it.

:func:`spawn_writer` starts ``python -m hfmcd.record.writer`` with a fresh interpreter
(:mod:`subprocess`, not ``fork``: the daemon has threads), a pipe for the frames (its write
end non-blocking once the configuration is in) and a shared status block;
:func:`end_writer` closes the pipe, which makes the writer finish its file, and joins it.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import hfmcd
from hfmcd.errors import RecordError
from hfmcd.record.config import RecorderConfig
from hfmcd.record.transport import KIND_CONFIG, StatusBlock, encode_frame, write_all_blocking


def _set_pipe_size(fd: int, wanted: int) -> int:
    """Grow the pipe to `wanted` bytes, or as far as allowed; returns the size it has."""
    try:
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, wanted)
    except OSError:
        try:
            limit = int(Path("/proc/sys/fs/pipe-max-size").read_text())
            fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, min(wanted, limit))
        except (OSError, ValueError):
            pass
    return fcntl.fcntl(fd, fcntl.F_GETPIPE_SZ)


def _deprioritise(pid: int) -> None:
    """Make the writer SCHED_IDLE at once: it inherits the caller's policy (say the loop's
    SCHED_FIFO), and its start-up (imports, some 100 ms) must not run at that priority.
    The writer sets it again itself; a refusal here is harmless."""
    try:
        os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        pass


@dataclass
class WriterProcess:
    """One writer process and its two channels (the pipe's write end, the status block)."""

    proc: subprocess.Popen[bytes]
    fd: int
    status: StatusBlock
    capacity: int
    fd_open: bool = True

    def close_fd(self) -> None:
        """Close the pipe's write end once (its number may be reused afterwards)."""
        if self.fd_open:
            self.fd_open = False
            try:
                os.close(self.fd)
            except OSError:
                pass


def spawn_writer(config: RecorderConfig, meta: Mapping[str, Mapping[str, str]]) -> WriterProcess:
    """Start a writer process and hand it its configuration (the pipe is empty, so the
    frame goes in at once). Raises RecordError if the process cannot be started."""
    status = StatusBlock.create()
    read_fd, write_fd = os.pipe()
    capacity = _set_pipe_size(write_fd, config.queue_capacity_bytes)
    env = dict(os.environ)
    package_root = str(Path(hfmcd.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "hfmcd.record.writer", "--status-fd", str(status.fd)],
            stdin=read_fd,
            stdout=subprocess.DEVNULL,
            pass_fds=(status.fd,),
            start_new_session=True,
            env=env,
        )
    except OSError as exc:
        os.close(write_fd)
        status.close()
        raise RecordError(f"cannot start the record writer ({sys.executable}): {exc}") from exc
    finally:
        os.close(read_fd)
    _deprioritise(proc.pid)
    w = WriterProcess(proc, write_fd, status, capacity)
    try:
        write_all_blocking(write_fd, encode_frame(KIND_CONFIG, 0, {"config": config.to_dict(), "metadata": dict(meta)}))
    except OSError as exc:
        end_writer(w, timeout_s=1.0)
        raise RecordError(f"record writer did not take its configuration: {exc}") from exc
    os.set_blocking(write_fd, False)
    return w


def end_writer(w: WriterProcess, timeout_s: float) -> None:
    """Close the pipe (the writer then finishes its file) and join the process: terminated
    after `timeout_s`, killed 3 s later. The status block stays readable."""
    w.close_fd()
    try:
        w.proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        w.proc.terminate()
        try:
            w.proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()
