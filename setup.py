"""Build of hfmcd: the metadata is in pyproject.toml; this file only adds the compiled core.

The pure core (estimation, control, safety; ``hfmcd.core``) is plain, fully typed Python
with no I/O, the kind of code mypyc compiles to C extension modules that run the same
operations on the same IEEE-754 doubles faster (core.step 1.3–1.7×, docs/performance.md). So the
build compiles those modules where it can and falls back to the pure-Python modules where
it cannot (no C compiler, no Python headers), as PyYAML does with its C extension:

* ``HFMCD_COMPILE=0`` builds pure Python on purpose;
* a failed compilation removes whatever it had built and says so; the install goes on;
* a successful one writes ``hfmcd/_compiled.json``: each compiled module's source hash,
  which ``hfmcd.accel`` checks at import so that a source edited after the build runs as
  the edited source (pure), never as the stale compiled module.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
MANIFEST = Path("hfmcd") / "_compiled.json"
# the modules the loop runs every period: the pure core, and the simulated chair's physics
# (its nodes, sensors and riders validate their settings by name: left as Python, like
# NOT_COMPILED below)
COMPILED_PACKAGES = ("hfmcd/estimation", "hfmcd/control", "hfmcd/safety")
COMPILED_FILES = ("hfmcd/core.py", "hfmcd/sim/closedloop.py", "hfmcd/sim/plant.py", "hfmcd/sim/scenarios.py",
                  "hfmcd/sim/simulation.py")


# Left as Python: the modules whose public constructors take a caller's values and refuse
# wrong ones by name (ParameterError); compiled, a wrong type would be refused before that,
# by a TypeError that names no parameter.
NOT_COMPILED = {"hfmcd/control/discrete.py", "hfmcd/control/fractional.py", "hfmcd/control/sensorless.py",
                "hfmcd/estimation/encoder.py", "hfmcd/estimation/operational_observer.py",
                "hfmcd/estimation/speed_observer.py", "hfmcd/safety/config.py", "hfmcd/safety/inputs.py"}


def compiled_sources() -> list[str]:
    files = list(COMPILED_FILES)
    for pkg in COMPILED_PACKAGES:
        files += sorted(str(p.relative_to(ROOT)) for p in (ROOT / pkg).glob("*.py") if p.name != "__init__.py")
    return sorted(f for f in files if f not in NOT_COMPILED)


def manifest_text(sources: list[str]) -> str:
    modules = {s[:-3].replace("/", "."): hashlib.sha256((ROOT / s).read_bytes()).hexdigest() for s in sources}
    return json.dumps({"compiler": "mypyc", "modules": modules}, indent=1, sort_keys=True) + "\n"


class OptionalBuildExt(build_ext):
    """build_ext that leaves a pure-Python install behind instead of failing."""

    def run(self) -> None:
        # (the artefacts of an earlier build are gone already: remove_compiled, below)
        try:
            super().run()
        except Exception as exc:  # a compiler error is any of distutils' errors
            self._give_up(exc)
            return
        text = manifest_text(SOURCES)
        (ROOT / MANIFEST).write_text(text)
        if not self.inplace:
            target = Path(self.build_lib) / MANIFEST
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)

    def _give_up(self, exc: Exception) -> None:
        remove_compiled()
        for path in self.get_outputs():
            Path(path).unlink(missing_ok=True)
        print(f"hfmcd build: compiling the core failed ({type(exc).__name__}: {exc}); installing the "
              "pure-Python core (same results, slower; docs/performance.md)", file=sys.stderr)


def remove_compiled() -> None:
    """Remove what an earlier in-place build left (extensions, manifest), before building:
    Python prefers an extension to the .py beside it, so an old one of a module no longer
    compiled, or of a build that now fails, must not stay behind."""
    (ROOT / MANIFEST).unlink(missing_ok=True)
    for ext in [*(ROOT / "hfmcd").rglob("*.cpython-*.so"), *ROOT.glob("*__mypyc.cpython-*.so")]:
        ext.unlink()


SOURCES = compiled_sources()
ext_modules = []
# only for a command that builds: the metadata steps of an install (egg_info, dist_info)
# need no translation, which takes a minute
BUILDS = {"build", "build_ext", "bdist_wheel", "editable_wheel", "develop", "install"}
building = bool(BUILDS & set(sys.argv[1:]))
if building:
    remove_compiled()
if building and os.environ.get("HFMCD_COMPILE", "1") != "0":
    try:
        from mypyc.build import mypycify
    except ImportError:
        print("hfmcd build: mypyc is not installed; installing the pure-Python core", file=sys.stderr)
    else:
        try:
            ext_modules = mypycify(SOURCES, opt_level="3", debug_level="0")
        except (Exception, SystemExit) as exc:  # mypy's type errors end in SystemExit
            print(f"hfmcd build: mypyc could not translate the core ({exc!r}); installing the pure-Python "
                  "core", file=sys.stderr)

setup(ext_modules=ext_modules, cmdclass={"build_ext": OptionalBuildExt})
