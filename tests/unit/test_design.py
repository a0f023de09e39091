"""`hfmcd design`: the numbers it prints agree with the transfer functions they describe,
checked independently (frequency responses, polynomial roots), not by re-typing formulas."""

from __future__ import annotations

import contextlib
import io
import math
import sys

import numpy as np
import pytest
from scipy import signal

from hfmcd.cli import main as cli_main
from hfmcd.cli.design import design_report, report_text, responses
from hfmcd.control.metrics import closed_loop_tf
from hfmcd.errors import ParameterError
from hfmcd.params.mapping import default_params


def _gain(tf, w):
    _, h = signal.freqs(tf[0], tf[1], worN=[w])
    return abs(h[0])


def _hfmcd(*argv):
    saved = dict(cli_main.SUBCOMMANDS)
    cli_main.SUBCOMMANDS["design"] = "hfmcd.cli.design"
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli_main.main(list(argv))
    finally:
        cli_main.SUBCOMMANDS.clear()
        cli_main.SUBCOMMANDS.update(saved)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def report():
    return design_report(default_params())


def test_the_forward_corner_is_where_the_achieved_response_is_3_db_down(report):
    open_tf, closed_tf, _ = responses(report.config)["forward"]
    dc = _gain(closed_tf, 1e-6)
    c = report.config
    # the impedance seen by a disturbance: 1/(B + B_d) at DC (4.1)
    assert dc == pytest.approx(1.0 / (c.chair.B_theta + c.attenuation.B_d), rel=1e-9)
    # J_d = 0: first order, so |H| = dc/√2 exactly at the corner (tolerance: rounding only)
    assert _gain(closed_tf, report.forward_corner_rad_s) == pytest.approx(dc / math.sqrt(2.0), rel=1e-9)
    assert _gain(open_tf, report.forward_open_corner_rad_s) == pytest.approx(
        _gain(open_tf, 1e-6) / math.sqrt(2.0), rel=1e-6)
    assert report.forward_speed_ratio == pytest.approx(dc / _gain(open_tf, 1e-9), rel=1e-9)


def test_the_sensorless_response_has_the_dc_gain_k_prime(report):
    """With J_n = J, B_n = B the low-pass observer drops out at DC: ω/τ = K' (5.8)."""
    _, closed_tf, _ = responses(report.config)["sensorless"]
    assert _gain(closed_tf, 1e-7) == pytest.approx(report.metrics.K_prime, rel=1e-6)
    # and at high frequency the chair's own inertia: |H| → 1/(J ω) (jerk peak 1/J, (5.11))
    w = 1e4
    assert _gain(closed_tf, w) * w == pytest.approx(report.metrics.jerk_peak, rel=1e-2)


def test_the_stability_table_agrees_with_the_roots_of_the_loop(report):
    """Each cell, checked on a grid of real chairs in the box by the roots of the closed
    loop's denominator (with the observer filter): every root in the left half plane for a
    'stable' cell; for an unstable cell, a chair with a root in the right half plane is
    found on the box's edges (the edge theorem's witnesses)."""
    t = report.table
    s = report.config.sensorless
    Js = np.linspace(*t.J_range, 9)
    Bs = np.linspace(*t.B_range, 9)

    def worst(jn, bn, grid):
        return max(max(np.roots(closed_loop_tf(J, B, s.J_M, s.B_M, s.A, jn, bn, s.dob_cutoff_rad_s)[1]).real)
                   for J, B in grid)

    box = [(J, B) for J in Js for B in Bs]
    edges = [(J, B) for J in Js for B in Bs if J in t.J_range or B in t.B_range]
    stable_cells = unstable_cells = 0
    for jn, row in zip(t.J_n, t.stable):
        for bn, ok in zip(t.B_n, row):
            if ok:
                assert worst(jn, bn, box) < 0.0, (jn, bn)
                stable_cells += 1
            else:
                assert worst(jn, bn, edges) > 0.0, (jn, bn)
                unstable_cells += 1
    assert stable_cells and unstable_cells, "the table should show both"


def test_a_narrow_box_around_the_nominal_chair_is_stable(report):
    """J_n = J, B_n = B is the matched observer: stable for the chair it models."""
    rep = design_report(default_params(), range_fraction=0.0)
    s = rep.config.sensorless
    i = rep.table.J_n.index(s.J_n)
    j = rep.table.B_n.index(s.B_n)
    assert rep.table.stable[i][j] and rep.robust_box.stable


def test_the_position_type_numbers_are_the_poles_of_its_response():
    params = default_params().with_changes({"lateral.type": 2, "lateral.K_P": 120.0, "lateral.K_D": 20.0})
    rep = design_report(params)
    _, closed_tf, _ = responses(rep.config)["lateral"]
    poles = np.roots(closed_tf[1])
    assert len(poles) == 2
    wn = abs(poles[0])
    assert wn == pytest.approx(rep.lateral["omega_n_rad_s"], rel=1e-9)
    assert -poles[0].real / wn == pytest.approx(rep.lateral["zeta"], rel=1e-9)
    # a constant d_lat leaves Δθ = d/K_P: the heading error per N·m is r/(track K_P)
    c = rep.config.chair
    assert rep.lateral["heading_per_nm"] == pytest.approx(c.wheel_radius_m / c.track_m / 120.0)


def test_the_force_type_rejects_a_constant_lateral_disturbance(report):
    open_tf, closed_tf, _ = responses(report.config)["lateral"]
    assert _gain(closed_tf, 1e-6) < 1e-4 * _gain(open_tf, 1e-6)     # a zero at DC: 1 − Q
    tau = report.lateral["tau_s"]
    assert report.lateral["corner_q_rad_s"] == 1.0 / tau


def test_the_rollback_speed_is_the_attenuated_steady_state(report):
    """Hands off on 1:20: gravity torque J g sin φ / r on θ, the speed r·|H(0)|·d."""
    c = report.config
    _, closed_tf, _ = responses(c)["forward"]
    d = c.chair.J_theta * 9.80665 * math.sin(math.atan(1 / 20)) / c.chair.wheel_radius_m
    assert report.rollback_m_s == pytest.approx(c.chair.wheel_radius_m * _gain(closed_tf, 1e-9) * d, rel=1e-6)


def test_the_text_names_every_number(report):
    text = report_text(report)
    for words in ("K'", "τ_b'", "τ_l", "τ_h", "jerk peak", "stopping-force ratio", "(5.15)",
                  "robust stability", "corner", "lateral rejection, force type", "<- configured J_n"):
        assert words in text, words


def test_design_with_a_config_file_and_its_errors(tmp_path):
    cfg = tmp_path / "p.yaml"
    cfg.write_text("attenuation:\n  B_d: 40.0\n")
    rc, out, err = _hfmcd("design", "--config", str(cfg))
    assert rc == 0, err
    assert "B_d = 40" in out
    rep = design_report(default_params().with_changes({"attenuation.B_d": 40.0}))
    assert f"{rep.forward_corner_rad_s:.3g} rad/s" in out
    cfg.write_text("attenuation:\n  B_d: 400.0\n")
    rc, _, err = _hfmcd("design", "--config", str(cfg))
    assert rc == 78 and "attenuation.B_d = 400.0" in err and "Traceback" not in err
    rc, _, err = _hfmcd("design", "--range", "1.5")
    assert rc == 78 and "--range" in err
    with pytest.raises(ParameterError):
        design_report(default_params(), range_fraction=-0.1)


def test_design_plot_writes_a_png_or_says_how_to_get_matplotlib(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    out = tmp_path / "bode.png"
    rc, _, err = _hfmcd("design", "--plot", str(out))
    assert rc == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    rc, _, err = _hfmcd("design", "--plot", str(tmp_path / "b2.png"))
    assert rc == 1 and err.count("\n") == 1 and "pip install 'hfmcd[plot]'" in err


def test_the_box_checked_by_default_is_the_validated_one_and_the_defaults_pass_it(report):
    """The default box is the one the daemon validates (sensorless J_real_*, B_real_*),
    the report says so, and the shipped defaults are stable over it (the ±50 % box used to
    be the default and marked them UNSTABLE: it holds chairs no rider sits in)."""
    s = report.config.sensorless
    assert report.table.J_range == (s.J_real_min, s.J_real_max)
    assert report.table.B_range == (s.B_real_min, s.B_real_max)
    assert report.table.fraction is None and report.robust_box.stable
    text = report_text(report)
    assert "the box the daemon validates" in text and "UNSTABLE" not in text
    wide = design_report(default_params(), range_fraction=0.5)
    assert "--range" in wide.table.box and not wide.robust_box.stable


def test_the_margin_is_the_edge_of_stability(report):
    """margin_fraction F: every chair within ±F of J, B is stable, and some chair within
    ±(F + 0.002) is not (bisection to 1e-4; 0.002 leaves room)."""
    from hfmcd.control.metrics import robust_stability

    s = report.config.sensorless
    J, B, F = report.J_wheel, report.B_wheel, report.margin_fraction
    assert 0.1 < F < 0.9

    def box(f):
        return robust_stability((J * (1 - f), J * (1 + f)), (B * (1 - f), B * (1 + f)),
                                s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s).stable

    assert box(F) and not box(F + 0.002)
    assert f"±{100 * F:.1f}%" in report_text(report)


def test_a_design_harder_to_stop_than_an_uncontrolled_chair_is_warned_with_the_figure(report):
    """B_M = 1 > B = 0.5: door ratio B_M (B + A)/(B (B_M + A)) = 1·10.5/(0.5·11) = 1.91."""
    assert report.stopping_warning == ""
    rep = design_report(default_params().with_changes({"sensorless.B_M": 1.0}))
    assert "WARNING" in rep.stopping_warning and "1.91×" in rep.stopping_warning
    assert rep.stopping_warning in report_text(rep)
