"""A fingerprint of the built core, so that a replay can tell a changed machine from a bug.

``hfmcd replay --check`` is bit for bit only where the core is built to the same numbers:
its blocks are discretised once at start-up with scipy (matrix exponentials, pole
placement, the Riccati solution), and numpy/scipy's BLAS and LAPACK pick code paths by CPU
features, so another machine's coefficients may differ in the last bits (measured: 2e-13
relative between this host and the emulated vcan VM, docs/replay.md). The record's ``core``
metadata says what the daemon's core was built to:

* ``coefficients``: SHA-256 of every number the built core holds (each block's matrices,
  gains and configuration: floats by their 64 bits, numpy arrays as float64 bytes, walked
  in a fixed order) — what rounding in the numerical libraries changes;
* ``code``: SHA-256 of the source of the pure core (``hfmcd.core``, ``hfmcd.estimation``,
  ``hfmcd.control``, ``hfmcd.safety``) — what another version of hfmcd changes;
* ``numpy``, ``scipy``, ``python``, ``machine``, ``cpu`` (model and the vector features BLAS
  dispatches on): what a reader needs to see why two fingerprints differ.

:func:`compare_fingerprints` turns two of them into the sentence the replay prints.
"""

from __future__ import annotations

import enum
import hashlib
import importlib
import math
import pkgutil
import platform
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

CORE_PACKAGES = ("hfmcd.core", "hfmcd.estimation", "hfmcd.control", "hfmcd.safety")
_CPU_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "neon", "asimd")
_DOUBLE = struct.Struct("<d")
_MAX_DEPTH = 12


def _feed(h: Any, obj: Any, seen: set[int], depth: int) -> None:
    """Hash `obj`'s numbers and structure into `h`, deterministically (no ids, no set or
    dict order). Callables, modules and classes are skipped: they are code, not numbers."""
    if depth > _MAX_DEPTH:
        return
    if isinstance(obj, bool) or obj is None:
        h.update(b"b" + repr(obj).encode())
    elif isinstance(obj, enum.Enum):
        h.update(b"e" + f"{type(obj).__name__}.{obj.name}".encode())
    elif isinstance(obj, int):
        h.update(b"i" + str(int(obj)).encode())
    elif isinstance(obj, float):
        h.update(b"f" + _DOUBLE.pack(obj) if not math.isnan(obj) else b"fnan")
    elif isinstance(obj, str):
        h.update(b"s" + obj.encode())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(b"a" + str(a.shape).encode() + a.dtype.str.encode())
        if a.dtype.kind in "fiubc":
            h.update(a.tobytes())
        else:                       # objects, strings: by value, never by pointer
            _feed(h, a.tolist(), seen, depth + 1)
    elif isinstance(obj, np.generic):
        _feed(h, obj.item(), seen, depth)
    elif callable(obj) or isinstance(obj, type) or type(obj).__name__ == "module":
        return
    elif id(obj) in seen:
        h.update(b"r")              # a cycle back to an object on the current path
    else:
        # ``seen`` is the path from the root, not every object met so far: a block or
        # config shared between two places (the core's block cache reuses them) is hashed
        # in each, so the hash depends on the numbers only, never on which objects happen
        # to be shared
        seen.add(id(obj))
        try:
            _feed_container(h, obj, seen, depth)
        finally:
            seen.discard(id(obj))


def _feed_container(h: Any, obj: Any, seen: set[int], depth: int) -> None:
    """The containers and objects of :func:`_feed`, by value."""
    if isinstance(obj, Mapping):
        items = sorted(obj.items(), key=lambda kv: repr(kv[0]))
        h.update(b"{")
        for k, v in items:
            _feed(h, k, seen, depth + 1)
            _feed(h, v, seen, depth + 1)
        h.update(b"}")
    elif isinstance(obj, (tuple, list)):
        h.update(b"(")
        for v in obj:
            _feed(h, v, seen, depth + 1)
        h.update(b")")
    elif isinstance(obj, (set, frozenset)):
        h.update(b"<")
        for v in sorted(obj, key=repr):
            _feed(h, v, seen, depth + 1)
        h.update(b">")
    else:
        h.update(b"o" + type(obj).__qualname__.encode())
        for name in sorted(_attributes(obj)):
            h.update(b"." + name.encode())
            _feed(h, getattr(obj, name), seen, depth + 1)


def _attributes(obj: Any) -> set[str]:
    names = set(getattr(obj, "__dict__", {}))
    for cls in type(obj).__mro__:
        # a mypyc-compiled class keeps its attributes in C slots listed here
        names.update(cls.__dict__.get("__mypyc_attrs__", ()))
        slots = cls.__dict__.get("__slots__", ())
        names.update((slots,) if isinstance(slots, str) else slots)
    return {n for n in names if hasattr(obj, n) and not n.startswith("__")}


def coefficients_sha256(core: object) -> str:
    """Hex SHA-256 of the numbers a built core holds (module docstring)."""
    h = hashlib.sha256()
    _feed(h, core, set(), 0)
    return h.hexdigest()


def _source(origin: str) -> Path:
    """The ``.py`` a module was built from: itself, or beside its compiled extension
    (``core.cpython-311-x86_64-linux-gnu.so`` → ``core.py``), so that the compiled and the
    pure build of the same source hash alike."""
    path = Path(origin)
    return path if path.suffix == ".py" else path.with_name(path.name.split(".", 1)[0] + ".py")


def code_sha256(packages: tuple[str, ...] = CORE_PACKAGES) -> str:
    """Hex SHA-256 of the source files of the pure core's modules, in name order."""
    h = hashlib.sha256()
    files: dict[str, Path] = {}
    for name in packages:
        mod = importlib.import_module(name)
        files[name] = _source(mod.__file__ or "")
        for info in pkgutil.walk_packages(getattr(mod, "__path__", []), prefix=name + "."):
            spec = info.module_finder.find_spec(info.name, None)  # type: ignore[call-arg]
            if spec is not None and spec.origin:
                files[info.name] = _source(spec.origin)
    for name in sorted(files):
        h.update(name.encode() + b"\0")
        try:
            h.update(files[name].read_bytes())
        except OSError:
            h.update(b"<unreadable>")
    return h.hexdigest()


def _cpu() -> str:
    """CPU model and the vector features BLAS/LAPACK dispatch on (Linux /proc/cpuinfo)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "Model", "Hardware") and model in ("", platform.machine()):
                model = value.strip()
            elif key in ("flags", "Features"):
                flags = set(value.split())
                break
    except OSError:
        pass
    present = [f for f in _CPU_FEATURES if f in flags]
    return f"{model}; {' '.join(present) or 'no vector features listed'}"


def core_fingerprint(core: object) -> dict[str, str]:
    """The ``core`` metadata record of a built core (module docstring)."""
    import scipy

    return {
        "coefficients": coefficients_sha256(core),
        "code": code_sha256(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu": _cpu(),
    }


def compare_fingerprints(recorded: Mapping[str, str] | None, here: Mapping[str, str]) -> str | None:
    """Why a replay here may not be bit for bit the record, or None when the record's core
    was built to the same numbers from the same code (or the record has no fingerprint:
    then nothing can be said, and a check is as strict as ever)."""
    if not recorded or "coefficients" not in recorded:
        return None
    same_numbers = recorded.get("coefficients") == here["coefficients"]
    same_code = recorded.get("code") == here["code"]
    if same_numbers and same_code:
        return None
    libs = [f"{k} {recorded.get(k, '?')} here {here[k]}" for k in ("numpy", "scipy", "python", "machine", "cpu")
            if recorded.get(k) != here[k]]
    where = ("; ".join(libs)) if libs else "the same library versions and CPU features"
    parts = []
    if not same_code:
        parts.append("the core's code differs from this version of hfmcd (another build)")
    if not same_numbers:
        parts.append("the core's discretised coefficients differ from the ones built here "
                     f"(another machine or library build: {where})")
    return ("the record's core fingerprint differs: " + ", and ".join(parts)
            + "; bit-exactness is not expected")
