"""hfmcd.accel: a compiled core runs only while it matches its source (hfmcd/accel.py)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest

import hfmcd
from hfmcd import accel


def _tree(tmp_path: Path) -> tuple[Path, Path]:
    """A package `pkgx` with one module, and a manifest of it as a build would write it."""
    pkg = tmp_path / "pkgx"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    src = pkg / "mod.py"
    src.write_text("VALUE = 'source'\n")
    manifest = tmp_path / "_compiled.json"
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    manifest.write_text(json.dumps({"compiler": "mypyc", "modules": {"pkgx.mod": digest}}))
    return manifest, src


def test_no_manifest_means_pure(tmp_path):
    assert accel.decide(tmp_path / "missing.json", tmp_path, {}) == ("pure", None, None)


@pytest.mark.parametrize("text", ["", "{", "[]", '{"modules": 3}', '{"other": {}}'])
def test_an_unreadable_manifest_counts_as_no_build(tmp_path, text):
    bad = tmp_path / "_compiled.json"
    bad.write_text(text)
    assert accel.read_manifest(bad) == {}
    assert accel.decide(bad, tmp_path, {})[0] == "pure"


def test_a_matching_source_runs_compiled(tmp_path):
    manifest, _ = _tree(tmp_path)
    assert accel.decide(manifest, tmp_path, {}) == ("compiled", None, None)


def test_an_edited_source_runs_from_source_with_a_warning_naming_the_file(tmp_path):
    manifest, src = _tree(tmp_path)
    src.write_text("VALUE = 'edited'\n")
    build, finder, warning = accel.decide(manifest, tmp_path, {})
    assert build.startswith("pure (stale:") and str(src) in build
    assert finder is not None and finder.modules == {"pkgx.mod"}
    assert warning is not None and str(src) in warning and "scripts/setup" in warning


def test_a_deleted_source_is_stale_too(tmp_path):
    manifest, src = _tree(tmp_path)
    src.unlink()
    assert accel.stale_modules(accel.read_manifest(manifest), tmp_path) == ["pkgx.mod"]


@pytest.mark.parametrize("value,pure", [("1", True), ("yes", True), ("0", False), ("", False)])
def test_hfmcd_pure_imports_the_source_on_purpose(tmp_path, value, pure):
    manifest, _ = _tree(tmp_path)
    build, finder, warning = accel.decide(manifest, tmp_path, {"HFMCD_PURE": value})
    assert (build == "pure (HFMCD_PURE)") == pure and (finder is not None) == pure and warning is None


def test_the_finder_loads_the_listed_module_from_its_source_only(tmp_path):
    _, src = _tree(tmp_path)
    finder = accel.SourceFirst(["pkgx.mod"], tmp_path)
    spec = finder.find_spec("pkgx.mod")
    assert spec is not None and spec.origin == str(src)
    assert finder.find_spec("pkgx.other") is None          # not listed: the normal import
    assert finder.find_spec("pkgx") is None
    sys.path.insert(0, str(tmp_path))
    sys.meta_path.insert(0, finder)
    try:
        import pkgx.mod  # type: ignore[import-not-found]
        assert pkgx.mod.VALUE == "source" and pkgx.mod.__file__ == str(src)
    finally:
        sys.meta_path.remove(finder)
        sys.path.remove(str(tmp_path))
        for name in ("pkgx.mod", "pkgx"):
            sys.modules.pop(name, None)


def test_this_process_runs_what_the_build_says():
    """Each compiled module of the manifest is loaded as an extension exactly when the
    build is `compiled`, and from its .py otherwise."""
    import importlib

    manifest = accel.read_manifest()
    for name in manifest:
        origin = importlib.import_module(name).__file__ or ""
        assert origin.endswith(".py") == (hfmcd.BUILD != "compiled"), (name, origin, hfmcd.BUILD)
