"""Live parameter changes against the daemon in real time: ``hfmcd run --sim standstill
--realtime`` as its own process (the monotonic clock, 500 Hz, the loop's GIL shared only with
its own builder thread), a client in this process making 100 ``param.set`` calls with new
values while the chair is ACTIVE, and the loop keeping its period (docs/daemon.md, "Live
parameter changes").

The daemon runs with SCHED_FIFO 50 (``realtime.sched_fifo_priority``, as the chair should;
the builder thread inherits it): under the default scheduler the other work on this machine
starves the loop by itself (3545 overruns in the control windows of one such run), and may
preempt the builder while it holds the GIL, which is the machine's doing, not the change's.
Where SCHED_FIFO is refused (no CAP_SYS_NICE) the daemon warns and runs without it.

The criterion. This 2-core machine is shared with other work, so the loop has overruns of
its own, changes or not. The test runs ten rounds, each a control window without changes
and a window of the same length with ten changes (new feedforward.alpha values, one after
the other, each reply awaited), and requires:

* no safety transition while it lasts: ACTIVE at every status read, none logged by the
  daemon. Five consecutive overruns stop the assist (safety.overrun_stop_count), which
  the in-loop rebuild did after 5 of 12 single changes here; a change costing the loop
  even one period in three would stop it within these 100;
* overruns in the change windows at most twice those in the control windows plus 10: the
  additive 10 takes a burst of other work landing in one window (an isolated stall here
  is 1-20 periods late in a row: docs/performance.md), the factor 2 a machine busier in
  half of the rounds; the in-loop rebuild cost at least one late period per change (100
  here, with the default 5 ms GIL switch interval several per change), far above that.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from hfmcd.ipc.client import ControlClient

ROOT = Path(__file__).resolve().parents[2]
ROUNDS, CHANGES_PER_ROUND = 10, 10
WINDOW_S = 2.0          # each window: ten changes take ~0.2-0.4 s of it here
START_TIMEOUT_S = 30.0  # the daemon's start (imports, warm-up, 1 s of start-up wait)
REALTIME_CONFIG = "realtime.sched_fifo_priority: 50\n"   # module docstring


def _wait_active(sock: str, daemon: subprocess.Popen) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        assert daemon.poll() is None, daemon.communicate()[1]
        if os.path.exists(sock):
            try:
                with ControlClient(sock, timeout_s=5.0) as c:
                    if c.request("status")["state"] == "ACTIVE":
                        return
            except (ConnectionError, TimeoutError):
                pass
        time.sleep(0.1)
    raise AssertionError(f"the daemon was not ACTIVE within {START_TIMEOUT_S} s")


def _loop(c: ControlClient) -> tuple[str, int]:
    st = c.request("status")
    return st["state"], st["loop"]["overruns"]


def test_100_live_changes_in_real_time_keep_the_loop_on_time(tmp_path):
    sock = str(tmp_path / "control.sock")
    config = tmp_path / "hfmcd.yaml"
    config.write_text(REALTIME_CONFIG)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    duration = ROUNDS * 2 * WINDOW_S + START_TIMEOUT_S + 10.0
    daemon = subprocess.Popen(
        [sys.executable, "-m", "hfmcd.cli.main", "run", "--sim", "standstill", "--realtime", "--no-record",
         "--mode", "conventional", "--socket", sock, "--config", str(config), "--duration", str(duration), "-v"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_active(sock, daemon)
        control = changing = 0
        states: set[str] = set()
        n = 0
        with ControlClient(sock, timeout_s=10.0) as c:
            for _ in range(ROUNDS):
                state, before = _loop(c)
                states.add(state)
                time.sleep(WINDOW_S)
                state, after = _loop(c)
                states.add(state)
                control += after - before
                t0 = time.monotonic()
                for _ in range(CHANGES_PER_ROUND):
                    alpha = round(0.8 + 0.01 * n, 2)     # a new value every time: no core cached for it
                    got = c.request("param.set", name="feedforward.alpha", value=alpha)
                    assert got["changed"] and got["value"] == alpha, got
                    n += 1
                busy = time.monotonic() - t0
                assert busy < WINDOW_S, f"ten changes took {busy:.2f} s"
                time.sleep(WINDOW_S - busy)
                state, end = _loop(c)
                states.add(state)
                changing += end - after
            st = c.request("status")
            assert c.request("param.get", name="feedforward.alpha")["value"] == round(0.8 + 0.01 * (n - 1), 2)
            c.request("stop")
        out, err = daemon.communicate(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.communicate()
    assert daemon.returncode == 0, err
    print(f"overruns: {control} in the control windows, {changing} in the change windows; "
          f"status: {st['params']}, {st['loop']}\n{out}")
    assert states == {"ACTIVE"}, states
    # the run's transitions: ACTIVE at the start, then only those of the shutdown `stop` began
    transitions = re.findall(r"^ +[0-9.]+ s  (\w+): (.*)$", out, re.M)
    assert transitions[0][0] == "ACTIVE" and all("operator stop" in why for _s, why in transitions[1:]), out
    assert changing <= 2 * control + 10, (changing, control)
    assert st["params"]["changes"]["applied"] == ROUNDS * CHANGES_PER_ROUND, st["params"]
