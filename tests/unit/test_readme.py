"""The README keeps its promises: two commands first, a parameter table equal to the schema."""

from __future__ import annotations

import importlib.machinery
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _update_readme():
    path = str(ROOT / "scripts" / "update-readme")
    loader = importlib.machinery.SourceFileLoader("update_readme", path)
    mod = importlib.util.module_from_spec(importlib.util.spec_from_loader("update_readme", loader))
    loader.exec_module(mod)
    return mod


def test_parameter_table_is_generated_from_the_schema() -> None:
    assert _update_readme().updated(README) == README, "run scripts/update-readme"


def test_readme_opens_with_the_two_commands() -> None:
    blocks = README.split("```")
    # the first two code blocks, before any other section
    first, second = blocks[1].strip(), blocks[3].strip()
    assert first.endswith("hfmcd run --sim") and "scripts/setup" in first
    assert second == "sh\nbash scripts/test"
    assert README.index("```") < README.index("## ")
