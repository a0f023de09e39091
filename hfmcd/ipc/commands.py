"""The parameter commands' daemon side: results shaped for the socket, and the rule of
when a parameter may change. Pure functions of ParamSets; the daemon's handler calls them
in the loop thread and swaps in the ParamSet they return at the tick boundary.

Validation order for a change (never trusting the client): the name must exist, the value
must have the parameter's type and lie in its range (ParamSet.with_changes raising
ParameterError -> ``invalid_param``), and then the parameter's ``When`` must allow it now
(RequestRefused ``refused``): LIVE any time, STANDBY only while the daemon is in STANDBY,
RESTART never at run time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hfmcd.ipc.protocol import ErrorCode, RequestRefused
from hfmcd.params.schema import ParamSet, ParamSpec, When


def describe(spec: ParamSpec, value: Any) -> dict[str, Any]:
    """One parameter as ``param list --json`` gives it."""
    return {"name": spec.name, "type": spec.type.__name__, "value": value, "default": spec.default,
            "min": spec.min, "max": spec.max, "min_exclusive": spec.min_exclusive, "unit": spec.unit,
            "description": spec.description, "group": spec.group, "when": spec.when.value}


def param_list(params: ParamSet) -> list[dict[str, Any]]:
    return [describe(s, params[s.name]) for s in params.schema]


def param_get(params: ParamSet, name: str) -> dict[str, Any]:
    return describe(params.schema[name], params[name])  # ParameterError if unknown


def param_diff(params: ParamSet, reference: ParamSet | None = None) -> list[dict[str, Any]]:
    """Parameters whose value differs from ``reference`` (default: the defaults)."""
    ref = params.schema.defaults() if reference is None else reference
    return [{**describe(s, params[s.name]), "reference": ref[s.name]}
            for s in params.schema if params[s.name] != ref[s.name]]


def apply_changes(params: ParamSet, changes: Mapping[str, Any], *, standby: bool,
                  state: str = "not STANDBY") -> ParamSet:
    """``params`` with ``changes`` validated and allowed now, or an exception naming the
    first parameter refused; nothing is applied unless everything is (a profile loads
    whole or not at all). ``standby``: the daemon is in STANDBY; ``state`` its name, for
    the message. A change to the value a parameter already has is always allowed."""
    new = params.with_changes(changes)  # unknown, wrong type, out of range: ParameterError
    for name in changes:
        spec = params.schema[name]
        if new[name] == params[name]:
            continue
        if spec.when is When.RESTART:
            raise RequestRefused(ErrorCode.REFUSED, f"{name} is read at start only: set it in the "
                                 "configuration file and restart hfmcd",
                                 {"name": name, "when": spec.when.value})
        if spec.when is When.STANDBY and not standby:
            raise RequestRefused(ErrorCode.REFUSED, f"{name} may change only in STANDBY (now {state}): "
                                 "select assist mode off and wait for STANDBY first",
                                 {"name": name, "when": spec.when.value, "state": state})
    return new


def param_set(params: ParamSet, name: str, value: Any, *, standby: bool,
              state: str = "not STANDBY") -> tuple[ParamSet, dict[str, Any]]:
    """(new ParamSet, the reply's result) for ``param.set``."""
    new = apply_changes(params, {name: value}, standby=standby, state=state)
    return new, {"name": name, "old": params[name], "value": new[name], "changed": new[name] != params[name]}
