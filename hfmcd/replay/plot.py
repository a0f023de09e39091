"""``hfmcd log plot``: one PNG of the signals a tuner looks at.

Five panels over the record's time (seconds since its first tick):

1. speed v̂ (`/state.velocity_m_s`), m/s, with the overspeed limit of the record's
   parameters;
2. pitch φ̂ and the slope estimate (`/state.pitch_rad`, `slope_rad`), degrees;
3. rider torque on each rim (`/tick.rim_torque_l_nm`, `_r_nm`, valid samples only), N·m;
4. the motor torque command per wheel (`/command.torque_l_nm`, `_r_nm`), the assist's
   share before the safety gate (feedforward + sensorless + one-hand) and the forward
   attenuation's (both wheels), N·m;
5. the safety state (`/safety.state`), a step plot.

matplotlib is an optional extra (``pip install hfmcd[plot]``); without it
:class:`PlotUnavailable` says so in one line. The Agg backend is used, so no display is
needed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from hfmcd.errors import HfmcdError
from hfmcd.record import open_record
from hfmcd.record import channels as ch
from hfmcd.record.codec import float_from_json
from hfmcd.replay.export import in_window
from hfmcd.replay.source import recorded_params
from hfmcd.types import NodeId, SafetyState

INSTALL_HINT = "plotting needs matplotlib: pip install 'hfmcd[plot]'"


class PlotUnavailable(HfmcdError, ImportError):
    """matplotlib is not installed."""


class PlotError(HfmcdError, ValueError):
    """The record has nothing to plot."""


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend; PlotUnavailable without matplotlib."""
    try:
        import matplotlib
    except ImportError:
        raise PlotUnavailable(INSTALL_HINT) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _f(value: Any) -> float:
    try:
        v = float_from_json(value)
    except ValueError:
        return math.nan
    return float(v) if isinstance(v, (int, float)) else math.nan


@dataclass
class Signals:
    """The plotted series, each a pair of lists (times in s since the first tick, values)."""

    t_state: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    pitch_deg: list[float] = field(default_factory=list)
    slope_deg: list[float] = field(default_factory=list)
    t_tick: list[float] = field(default_factory=list)
    rim_l: list[float] = field(default_factory=list)
    rim_r: list[float] = field(default_factory=list)
    t_cmd: list[float] = field(default_factory=list)
    cmd_l: list[float] = field(default_factory=list)
    cmd_r: list[float] = field(default_factory=list)
    assist: list[float] = field(default_factory=list)
    attenuation: list[float] = field(default_factory=list)
    t_safety: list[float] = field(default_factory=list)
    safety: list[int] = field(default_factory=list)
    overspeed_m_s: float | None = None
    end_s: float = 0.0


def read_signals(path: str, start_s: float | None = None, end_s: float | None = None) -> Signals:
    """The series of the plot from one pass over the record (RecordError if not MCAP)."""
    sig = Signals()
    t0: int | None = None
    with open_record(path) as r:
        try:
            sig.overspeed_m_s = recorded_params(r.metadata_records(), r.path)["safety.overspeed_m_s"]
        except HfmcdError:
            pass      # not the daemon's record: no limit line
        for topic, t_ns, data in r.raw_messages((ch.TICK, ch.STATE, ch.COMMAND, ch.SAFETY)):
            if t0 is None:
                t0 = t_ns
            if not in_window(t_ns - t0, start_s, end_s):
                continue
            t = (t_ns - t0) * 1e-9
            try:
                m = json.loads(data)
                _add(sig, topic, t, m)
            except (ValueError, TypeError, KeyError, IndexError, AttributeError):
                continue       # a damaged message: left out of the plot
            sig.end_s = t
    if not (sig.t_state or sig.t_tick or sig.t_cmd):
        raise PlotError(f"{path}: no /state, /tick or /command messages to plot")
    return sig


def _add(sig: Signals, topic: str, t: float, m: dict[str, Any]) -> None:
    if topic == ch.STATE:
        sig.t_state.append(t)
        sig.speed.append(_f(m["velocity_m_s"]))
        sig.pitch_deg.append(math.degrees(_f(m["pitch_rad"])))
        sig.slope_deg.append(math.degrees(_f(m.get("slope_rad", math.nan))))
    elif topic == ch.TICK:
        valid = m["valid"]
        sig.t_tick.append(t)
        sig.rim_l.append(_f(m["rim_torque_l_nm"]) if valid[NodeId.RIM_L] else math.nan)
        sig.rim_r.append(_f(m["rim_torque_r_nm"]) if valid[NodeId.RIM_R] else math.nan)
    elif topic == ch.COMMAND:
        sig.t_cmd.append(t)
        sig.cmd_l.append(_f(m["torque_l_nm"]))
        sig.cmd_r.append(_f(m["torque_r_nm"]))
        sig.assist.append(sum(_f(m.get(f"{n}_{s}_nm", 0.0))
                              for n in ("feedforward", "sensorless", "onehand") for s in "lr"))
        sig.attenuation.append(_f(m.get("attenuation_l_nm", 0.0)) + _f(m.get("attenuation_r_nm", 0.0)))
    elif topic == ch.SAFETY:
        sig.t_safety.append(t)
        sig.safety.append(int(SafetyState[m["state"]]))


def plot_record(path: str, out_png: str, *, start_s: float | None = None,
                end_s: float | None = None, title: str | None = None, dpi: int = 110) -> Signals:
    """Write the PNG; returns the signals plotted. PlotUnavailable without matplotlib."""
    plt = pyplot()
    sig = read_signals(path, start_s, end_s)
    fig, ax = plt.subplots(5, 1, sharex=True, figsize=(11, 11),
                           gridspec_kw={"height_ratios": [1, 1, 1, 1.2, 0.7]})
    a = ax[0]
    a.plot(sig.t_state, sig.speed, lw=0.9, label="v̂")
    if sig.overspeed_m_s is not None:
        for lim in (sig.overspeed_m_s, -sig.overspeed_m_s):
            a.axhline(lim, color="tab:red", lw=0.7, ls="--")
        a.plot([], [], color="tab:red", lw=0.7, ls="--", label="overspeed limit")
    a.set_ylabel("speed (m/s)")
    a = ax[1]
    a.plot(sig.t_state, sig.pitch_deg, lw=0.9, label="pitch φ̂ (nose-up +)")
    a.plot(sig.t_state, sig.slope_deg, lw=0.9, label="slope estimate (uphill +)")
    a.set_ylabel("angle (°)")
    a = ax[2]
    a.plot(sig.t_tick, sig.rim_l, lw=0.8, label="left rim")
    a.plot(sig.t_tick, sig.rim_r, lw=0.8, label="right rim")
    a.set_ylabel("rider torque (N·m)")
    a = ax[3]
    a.plot(sig.t_cmd, sig.cmd_l, lw=0.8, label="command, left")
    a.plot(sig.t_cmd, sig.cmd_r, lw=0.8, label="command, right")
    a.plot(sig.t_cmd, sig.assist, lw=0.8, color="0.45", label="assist share, both (before safety)")
    a.plot(sig.t_cmd, sig.attenuation, lw=0.8, color="tab:green", alpha=0.8,
           label="attenuation share, both (before safety)")
    a.set_ylabel("motor torque (N·m)")
    a = ax[4]
    if sig.t_safety:
        a.step(sig.t_safety + [sig.end_s], sig.safety + sig.safety[-1:], where="post", lw=1.2,
               color="tab:purple")
    a.set_yticks([s.value for s in SafetyState], [s.name for s in SafetyState], fontsize=8)
    a.set_ylim(-0.5, len(SafetyState) - 0.5)
    a.set_ylabel("safety")
    a.set_xlabel("time since the first tick (s)")
    for a in ax:
        a.grid(True, lw=0.4, alpha=0.6)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8, framealpha=0.8)
    fig.suptitle(title or path, fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(out_png, dpi=dpi)
    except OSError as exc:
        raise PlotError(f"{out_png}: cannot write: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return sig
