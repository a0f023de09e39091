"""A starved loop whose nodes answer late: the estimates stay bounded (the whole daemon).

The vcan soak (emulated VM: the loop starved of CPU, 5300 missed periods, compute p99
538 ms, the chair at rest, motors latched TIMEOUT → FAULT) showed a rider-torque estimate
of 7.7 MN·m. There the chair's answers often came after the loop had read the bus: the
motor and rim samples went stale for long stretches and came back for a few periods. The
simulated clock reproduces that pattern by silencing the nodes, and the CPU starvation
with ``loop.stall_ns`` (as tests/integration/test_daemon_faults.py does).

Before the fix (appendix B's speed observer predicting through any gap, then updating
with its one-period gain) this run's estimate grew by a factor of ~45 per stale stretch.
"""

from __future__ import annotations

import math

from test_daemon_support import Drive, level

from hfmcd.sim.rider import HandsOff

from hfmcd.types import MotorMode, SafetyState

STALE_NODES = ("MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R")
AT_REST = level("at-rest", HandsOff(), 30.0)    # the soak's chair: at rest, hands off


def test_estimates_stay_bounded_when_a_starved_loop_sees_its_nodes_stale_for_long_stretches(tmp_path):
    d = Drive(AT_REST, tmp_path, shutdown_max_s=0.2)
    try:
        d.armed()
        d.run_for(0.5)
        k0 = d.tick
        for cycle in range(8):
            for name in STALE_NODES:
                d.chair.nodes[name].inject(silent=True)
            for _ in range(500):                           # 1 s of periods without their samples
                d.loop.stall_ns = (3 * d.session.period_ns // 2) if cycle % 2 else 0
                d.step()
            for name in STALE_NODES:
                d.chair.nodes[name].inject(silent=False)
            d.run_for(0.006)                               # 3 periods of samples, then stale again
        d.run_for(1.0)
        outs = d.outputs
        tail = outs[-1]
        # the stale motors stopped the assist, and the overruns latched a fault; no torque since
        assert tail.safety.state == SafetyState.FAULT
        # (the motors damp: a silent node and a starved loop are not a failed motor path)
        assert tail.motor_mode == MotorMode.DAMPING and tail.torque_l_nm == tail.torque_r_nm == 0.0
        rec = d.record()
        states = [s for s in rec.data("/state") if s["tick"] >= k0]
        assert len(states) >= 8 * 503
        # The chair is at rest, hands off, and no torque acts: the rider torque is 0 and the
        # estimate sees only sensor noise and the observers' transients. 5 N·m is half the
        # rim-disagreement bound (SafetyConfig.rim_disagree_nm = 10); the fixed core shows
        # 2.8 N·m at most here (the restart's transient), the unfixed one 7e13 by the end.
        worst = max(abs(s["rider_torque_est_nm"]) for s in states)
        assert all(math.isfinite(s["rider_torque_est_nm"]) for s in states)
        assert worst < 5.0, worst
        assert max(abs(s["d_hat_l_nm"]) for s in states) < 5.0
        # at rest: one count in a period (1.5 mrad / 2 ms = 0.77 rad/s) is more than noise
        # and the quantisation make the wheel estimates show
        assert max(abs(s["omega_l_rad_s"]) for s in states) < 0.77
        assert max(abs(s["velocity_m_s"]) for s in states) < 0.77 * 0.3
    finally:
        d.close()
