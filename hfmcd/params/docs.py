"""The README's parameter table, generated from the schema (so the two cannot disagree)."""

from __future__ import annotations

from hfmcd.params.schema import ParamSpec, Schema


def _range(s: ParamSpec) -> str:
    if s.type is bool:
        return "true / false"
    num = (lambda x: str(int(x))) if s.type is int else (lambda x: f"{x:g}")
    lo = "−∞" if s.min is None else num(s.min)
    hi = "∞" if s.max is None else num(s.max)
    return f"{'(' if s.min_exclusive else '['}{lo}, {hi}]"


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_param_table(schema: Schema) -> str:
    """Markdown: one table per group, in schema order, with every parameter's name,
    default, range, unit, when it may change and what it does."""
    out: list[str] = [
        "`when`: **live** any time (applied at the next tick boundary), **standby** only in "
        "STANDBY, **restart** read at start only.",
    ]
    group = None
    for s in schema:
        if s.group != group:
            group = s.group
            out += ["", f"### {group}", "",
                    "| parameter | type | default | range | unit | when | description |",
                    "|---|---|---|---|---|---|---|"]
        out.append(f"| `{s.name}` | {s.type.__name__} | {_value(s.default)} | {_range(s)} | "
                   f"{_cell(s.unit)} | {s.when.value} | {_cell(s.description)} |")
    return "\n".join(out) + "\n"
