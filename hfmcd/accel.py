"""Which build of the core runs: the mypyc-compiled modules, or the pure-Python source.

``setup.py`` compiles the pure core where the machine can (docs/performance.md) and writes
``hfmcd/_compiled.json``: every compiled module with the SHA-256 of the source it was
compiled from. Python imports an extension module in preference to the ``.py`` beside it,
so a source edited after the build would silently run as the old compiled code. This
module, imported first by the ``hfmcd`` package, prevents that: when any compiled module's
source no longer matches its hash, *all* of them are imported from source (the compiled
modules call each other directly, so a mix is not safe), with a warning that says which
file changed and how to rebuild. ``HFMCD_PURE=1`` imports the source on purpose (the tests
compare the two builds bit for bit).

:data:`BUILD` says what was decided: ``"compiled"``, ``"pure"`` (never compiled), ``"pure
(HFMCD_PURE)"`` or ``"pure (stale: …)"``.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType

PACKAGE_DIR = Path(__file__).resolve().parent
MANIFEST = PACKAGE_DIR / "_compiled.json"


def read_manifest(path: Path = MANIFEST) -> dict[str, str]:
    """{module name: source SHA-256} of the compiled build, {} where there is none (or it
    cannot be read: then nothing counts as compiled, the safe side)."""
    try:
        data = json.loads(path.read_text())
        modules = data["modules"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {str(k): str(v) for k, v in modules.items()} if isinstance(modules, dict) else {}


def source_path(module: str, root: Path = PACKAGE_DIR.parent) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def stale_modules(manifest: Mapping[str, str], root: Path = PACKAGE_DIR.parent) -> list[str]:
    """The compiled modules whose source differs from the one they were compiled from."""
    stale = []
    for module, digest in sorted(manifest.items()):
        try:
            now = hashlib.sha256(source_path(module, root).read_bytes()).hexdigest()
        except OSError:
            now = ""
        if now != digest:
            stale.append(module)
    return stale


class SourceFirst(importlib.abc.MetaPathFinder):
    """Imports the named modules from their ``.py`` source, never from an extension."""

    def __init__(self, modules: Sequence[str], root: Path = PACKAGE_DIR.parent) -> None:
        self.modules = frozenset(modules)
        self.root = root

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in self.modules:
            return None
        src = source_path(fullname, self.root)
        return importlib.util.spec_from_file_location(fullname, src) if src.is_file() else None


def decide(manifest_path: Path = MANIFEST, root: Path = PACKAGE_DIR.parent,
           environ: Mapping[str, str] = os.environ) -> tuple[str, SourceFirst | None, str | None]:
    """(build, the finder to install or None, a warning or None): see the module docstring."""
    manifest = read_manifest(manifest_path)
    if not manifest:
        return "pure", None, None
    if environ.get("HFMCD_PURE", "") not in ("", "0"):
        return "pure (HFMCD_PURE)", SourceFirst(list(manifest), root), None
    stale = stale_modules(manifest, root)
    if not stale:
        return "compiled", None, None
    why = f"stale: {source_path(stale[0], root)} changed since the build"
    return (f"pure ({why})", SourceFirst(list(manifest), root),
            f"hfmcd: the compiled core is older than its source ({why}); running the pure-Python "
            "core: `bash scripts/setup` rebuilds it")


def _install() -> str:
    build, finder, warning = decide()
    if finder is not None:
        sys.meta_path.insert(0, finder)
    if warning is not None:
        warnings.warn(warning, RuntimeWarning, stacklevel=3)
    return build


BUILD = _install()
