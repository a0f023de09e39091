"""The pitch gyro checked against the encoders (hfmcd.estimation.gyro_check)."""

from __future__ import annotations

from hfmcd.estimation.gyro_check import GyroCheck, GyroCheckConfig

DT = 0.002
G = GyroCheck(GyroCheckConfig(dt=DT))


def play(gyro: list[float], enc: list[float]):
    s = G.initial_state()
    out = []
    for g, e in zip(gyro, enc):
        s, ok, rate = G.step(s, g, e, True)
        out.append((ok, rate))
    return s, out


def test_a_glitch_the_encoders_do_not_see_is_replaced_by_the_last_plausible_rate() -> None:
    n = 500
    gyro = [0.0] * n + [1.0] * 50 + [0.0] * n       # 1 rad/s for 100 ms (fig. 3.11)
    s, out = play(gyro, [0.0] * len(gyro))
    confirm = round(G.config.confirm_s / DT)
    glitch = out[n:n + 50]
    assert all(ok for ok, _ in glitch[:confirm])     # the first periods reach the observer
    assert not any(ok for ok, _ in glitch[confirm + 1:])
    # the last plausible level: what the first periods moved the slow mean to (τ 0.3 s)
    assert all(abs(rate) < 0.1 for _, rate in glitch[confirm + 1:])
    assert all(ok for ok, _ in out[n + 50:])          # believed again after
    assert s.rejected == 50 - confirm


def test_a_real_pitch_change_shows_in_the_encoders_and_is_believed() -> None:
    # the casters lift at 1 rad/s: the frame turns against the wheels, the encoders see it
    # through the speed observer's lag (first order, 25 ms)
    n = 500
    gyro = [0.0] * n + [1.0] * 100
    enc, e = [], 0.0
    for g in gyro:
        e += (g - e) * DT / 0.025
        enc.append(e)
    _, out = play(gyro, enc)
    assert all(ok for ok, _ in out)


def test_an_unexplained_but_lasting_change_is_believed_after_max_hold() -> None:
    n = 500
    gyro = [0.0] * n + [0.8] * 1000
    _, out = play(gyro, [0.0] * len(gyro))
    hold = round(G.config.max_hold_s / DT)
    assert out[-1][0] and not out[n + 20][0]
    assert sum(1 for ok, _ in out[n:] if not ok) <= hold + 1


def test_an_invalid_sample_is_not_plausible() -> None:
    s = G.initial_state()
    s, ok, _ = G.step(s, float("nan"), 0.0, True)
    assert not ok
    s, ok, _ = G.step(s, 0.1, 0.0, False)
    assert not ok
