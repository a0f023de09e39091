"""docs/safety.md carries the code's own interlock table and names every state and code."""

from __future__ import annotations

from pathlib import Path

from hfmcd.safety import INTERLOCKS, FaultCode
from hfmcd.safety.table import BEGIN, END, render_markdown
from hfmcd.types import SafetyState

DOC = Path(__file__).resolve().parents[2] / "docs" / "safety.md"


def test_docs_table_matches_the_code() -> None:
    text = DOC.read_text(encoding="utf-8")
    start, end = text.index(BEGIN), text.index(END) + len(END)
    assert text[start:end] == render_markdown(), (
        "docs/safety.md is out of date; regenerate the table with: .venv/bin/python -c "
        "\"from hfmcd.safety.table import render_markdown; print(render_markdown())\"")


def test_table_has_one_row_per_interlock() -> None:
    rows = [line for line in render_markdown().splitlines() if line.startswith("| 0x")]
    assert len(rows) == len(INTERLOCKS) == len(FaultCode) - 1
    assert all(line.count("|") == 6 for line in rows)   # no stray pipe breaks a row


def test_docs_name_every_state() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert all(s.name in text for s in SafetyState)
