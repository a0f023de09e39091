"""docs/accuracy.md carries bench/accuracy.py's own table, for the sources as they are.

The figures are seeded simulations of the pure core: the same sources give the same table
bit for bit. So the table is written by the bench (``--write``) together with the digest
of every source it depends on, and this test checks, cheaply:

- the digest in the document is the digest of the sources now: any change to the core,
  its blocks, the parameters, the simulator or the bench makes it fail until the table
  is regenerated (the figures may have moved);
- the table is the bench's output: one row, recomputed here (the appendix-B observer at
  64 counts/rev, a few seconds), appears in it verbatim, and the table has one well-formed
  row per row of the bench.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "accuracy.md"
REGENERATE = "regenerate it with: .venv/bin/python bench/accuracy.py --write"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_accuracy", ROOT / "bench" / "accuracy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def block(bench) -> str:
    text = DOC.read_text(encoding="utf-8")
    assert bench.BEGIN in text and bench.END in text, f"docs/accuracy.md has no generated table; {REGENERATE}"
    return text[text.index(bench.BEGIN):text.index(bench.END) + len(bench.END)]


def test_the_table_is_for_the_sources_as_they_are(bench, block) -> None:
    m = re.search(r"<!-- inputs sha256: ([0-9a-f]{64}) -->", block)
    assert m, f"the table carries no digest of its inputs; {REGENERATE}"
    assert m.group(1) == bench.input_digest(), (
        f"docs/accuracy.md's table was computed from other sources than these; {REGENERATE}")


def test_the_table_has_one_well_formed_row_per_bench_row(bench, block) -> None:
    rows = [line for line in block.splitlines() if line.startswith("| ") and not line.startswith("| claim")]
    assert len(rows) == len(bench.ROWS)
    for line in rows:
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        assert len(cells) == 4, line                     # no stray pipe splits a cell
        assert cells[3] in ("yes", "partly", "NO"), line
        assert not re.search(r"\b(nan|inf)\b", line, re.IGNORECASE), line


def test_a_recomputed_row_is_in_the_table_verbatim(bench, block) -> None:
    row = bench.row_appendix_b(64)
    assert bench.markdown_row(row) in block, f"the 64 counts/rev row differs from the bench's; {REGENERATE}"


def test_quick_mode_exits_non_zero_when_a_figure_cannot_be_computed(bench, monkeypatch, capsys) -> None:
    """--quick (CI) reports every row and fails on a row that raises or yields a NaN; a
    table of good rows passes. The rows here are stand-ins: no simulation runs."""
    def good():
        return bench.Row("good", "claim", "reference", "figure 1.0 m/s", "yes")

    def nan_row():
        return bench.Row("nan", "claim", "reference", "figure nan m/s", "NO")

    def broken():
        raise ValueError("no samples in the window")

    monkeypatch.setattr(bench, "ROWS", ((good, (), False),))
    assert bench.main(["--quick"]) == 0
    monkeypatch.setattr(bench, "ROWS", ((good, (), False), (nan_row, (), False), (broken, (), False),
                                        (broken, (), True)))
    assert bench.main(["--quick"]) == 1
    err = capsys.readouterr().err
    assert "nan: a figure is not a number" in err and "ValueError: no samples" in err
    assert err.count("ValueError") == 1                  # the slow row was left out


def test_the_digest_ignores_docstrings_but_not_code(bench, tmp_path) -> None:
    """Rewording a docstring leaves the figures as they are; a changed constant does not."""
    (tmp_path / "m.py").write_text('"""One."""\nX = 1\n', encoding="utf-8")
    base = bench._code((tmp_path / "m.py").read_text())
    assert bench._code('"""Two, reworded."""\n# a comment\nX = 1\n') == base
    assert bench._code('"""One."""\nX = 2\n') != base
