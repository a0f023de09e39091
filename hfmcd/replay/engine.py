"""Re-running the pure core on recorded tick inputs (open loop).

:class:`Replayer` holds what the daemon's loop held: the core built from the parameter
set, the core's state, and the key of the last `/safety` message. ``step(recorded_tick)``
applies the parameter changes that take effect at that tick (rebuilding the core from the
changed set and carrying its state on, as the daemon does), steps the core on the
recorded input and returns the outputs shaped exactly as the loop records them
(:func:`hfmcd.runtime.loop.command_record`, ``state_record``, ``safety_record``), so that
``hfmcd replay --check`` can compare them byte for byte.

Overrides (``--set``) replace a parameter for the whole replay: a recorded run-time change
of the same parameter is then not applied (and is listed in :attr:`Replayer.ignored`); a
recorded change of nothing but overridden parameters is skipped whole.
``loop.rate_hz`` cannot be overridden: the record was sampled at its rate, and the core
would integrate the same samples with another period.

Replay is open loop: the recorded chair does not react to replayed torques. A what-if
replay shows what the core would have commanded for the *recorded* motion; closed-loop
what-ifs need the simulator (``hfmcd run --sim``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

from hfmcd.core import TickOutput, build_core
from hfmcd.errors import ParameterError, RecordError
from hfmcd.params.mapping import core_config
from hfmcd.params.schema import ParamSet
from hfmcd.record.codec import encode_plain_json
from hfmcd.replay.source import ParamChange, RecordedTick
from hfmcd.runtime.loop import command_record, safety_key, safety_record, state_record
from hfmcd.runtime.service import fresh_state

# parameters a replay cannot change: the record's samples are bound to them
FIXED_IN_REPLAY = {"loop.rate_hz": "the record was sampled at this rate; replay cannot resample it"}


def parse_assignments(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``["NAME=VALUE", ...]`` -> ``{NAME: VALUE}`` (values are validated later, by the
    schema). ParameterError names an item without ``=`` or a name given twice."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError("--set", item, "must be NAME=VALUE, e.g. attenuation.B_d=40")
        if name in out:
            raise ParameterError(name, value, f"given twice (first {out[name]!r})")
        out[name] = value.strip()
    return out


def apply_overrides(params: ParamSet, overrides: Mapping[str, Any]) -> tuple[ParamSet, dict[str, Any]]:
    """The replay's parameter set and the overrides as validated values.

    ParameterError (from the schema) names an unknown parameter or a value out of its
    range; a parameter of :data:`FIXED_IN_REPLAY` is refused.
    """
    for name, why in FIXED_IN_REPLAY.items():
        if name in overrides:
            raise ParameterError(name, overrides[name], f"cannot be changed in a replay: {why} "
                                 f"({params[name]!r})")
    new = params.with_changes(overrides)
    return new, {name: new[name] for name in overrides}


class ReplayStep(NamedTuple):
    """The outputs of one replayed tick, as the loop records them."""

    output: TickOutput
    command: dict[str, Any]
    state: dict[str, Any]
    safety: dict[str, Any] | None     # None: the loop would write no `/safety` this tick


class Replayer:
    """The core of a record, stepped on its tick inputs (module docstring).

    `params`: the set the record started with; `overrides`: validated values (see
    :func:`apply_overrides`). Raises ParameterError if a block refuses the set.
    """

    def __init__(self, params: ParamSet, overrides: Mapping[str, Any] | None = None) -> None:
        self.overrides = dict(overrides or {})
        self.params = params.with_changes(self.overrides) if self.overrides else params
        self.core = build_core(core_config(self.params))
        self.state = self.core.initial_state()
        self._safety_key: tuple[Any, ...] | None = None
        self.applied: list[ParamChange] = []
        self.ignored: list[ParamChange] = []

    def apply(self, changes: tuple[ParamChange, ...]) -> None:
        """Put recorded changes in force, in their order, as the daemon's service did: the
        core rebuilt from the changed set, its state carried on, or begun afresh
        (:func:`hfmcd.runtime.service.fresh_state`) for a change that restarted
        estimation. Overridden names are left out; a change of nothing else is skipped."""
        for c in changes:
            wanted = {k: v for k, v in c.values.items() if k not in self.overrides}
            if len(wanted) < len(c.values):
                self.ignored.append(c)
            if not wanted:
                continue
            try:
                params = self.params.with_changes(wanted)
                core = build_core(core_config(params))
            except ParameterError as exc:
                raise ParameterError(exc.name, exc.value,
                                     f"{exc.allowed} (recorded change at tick {c.tick})") from None
            self.params, self.core = params, core
            if c.restarted:
                self.state = fresh_state(core, self.state)
            self.applied.append(c)

    def step(self, rec: RecordedTick) -> ReplayStep:
        if rec.changes:
            self.apply(rec.changes)
        try:
            self.state, out = self.core.step(self.state, rec.input)
        except (TypeError, ValueError, ArithmeticError, LookupError, AttributeError) as exc:
            # a /tick whose values have the wrong types (a corrupted or foreign record)
            raise RecordError(f"tick {rec.tick}: the core cannot step the recorded input "
                              f"({type(exc).__name__}: {exc})") from None
        key = safety_key(out)
        safety = None
        if key != self._safety_key or out.safety.transition:
            self._safety_key = key
            safety = safety_record(out)
        return ReplayStep(out, command_record(out), state_record(out), safety)


def encode(record: dict[str, Any] | None) -> bytes | None:
    """A replayed record as the writer encodes it (floats exact; see docs/record.md)."""
    return None if record is None else encode_plain_json(record)
