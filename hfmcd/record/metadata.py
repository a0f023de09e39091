"""Metadata records of a record file (DESIGN.md section 8): version, DBC, parameters.

MCAP metadata is a list of named string -> string maps. Every file of a record carries:

* ``hfmcd``: ``version`` (hfmcd), ``build`` (the core compiled or pure, hfmcd/accel.py),
  ``python``, ``mcap`` (the mcap library's version);
* ``dbc``: ``name``, ``text`` (the whole DBC file) and ``sha256`` (hex digest of its UTF-8
  text), so a record can always be decoded with the DBC that produced it;
* ``params``: ``json``, the parameter set in force when the file was opened, as JSON with
  sorted keys (changes during the file are on `/params`);
* ``core`` (when the writer is given the built core): its fingerprint
  (:mod:`hfmcd.record.fingerprint`: a hash of its coefficients, of the core's code, the
  numerical libraries and the CPU), so that a replay elsewhere can say why it is not exact;
* ``record``: written by the writer process for each file: ``clock`` (CLOCK_MONOTONIC:
  message times are monotonic ns), ``wall_minus_monotonic_ns`` (add it to a log time for
  UTC ns since the epoch), ``file_index``, ``opened_utc``.

A cleanly finished file also ends with ``record_end`` (counts of messages written and
dropped); a file cut off by a crash or power loss has none.
"""

from __future__ import annotations

import hashlib
import json
import platform
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from hfmcd import BUILD, __version__
from hfmcd.errors import ParameterError


def _mcap_version() -> str:
    try:
        return version("mcap")
    except PackageNotFoundError:
        return "unknown"


def dbc_sha256(dbc_text: str) -> str:
    """Hex SHA-256 of the DBC's UTF-8 text (what the ``dbc`` metadata's ``sha256`` holds)."""
    return hashlib.sha256(dbc_text.encode()).hexdigest()


def standard_metadata(
    *,
    dbc_text: str | None = None,
    dbc_name: str = "",
    params: Mapping[str, Any] | None = None,
    core: object | None = None,
) -> dict[str, dict[str, str]]:
    """The ``hfmcd``, ``dbc``, ``params`` and ``core`` metadata of a record.

    `params` must be JSON-serialisable (a nested mapping of plain values); `core` is the
    built core (``hfmcd.core.build_core(...)``) the run steps, fingerprinted.
    """
    meta: dict[str, dict[str, str]] = {
        "hfmcd": {"version": __version__, "build": BUILD, "python": platform.python_version(),
                  "mcap": _mcap_version()},
    }
    if dbc_text is not None:
        meta["dbc"] = {"name": dbc_name, "text": dbc_text, "sha256": dbc_sha256(dbc_text)}
    if params is not None:
        meta["params"] = {"json": json.dumps(params, sort_keys=True, allow_nan=False)}
    if core is not None:
        from hfmcd.record.fingerprint import core_fingerprint

        meta["core"] = core_fingerprint(core)
    return meta


def check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    """A copy of `metadata` after checking it is a map of names to str -> str maps.

    Raises ParameterError naming the first entry that is not.
    """
    out: dict[str, dict[str, str]] = {}
    if not isinstance(metadata, Mapping):
        raise ParameterError("metadata", type(metadata).__name__, "must be a mapping of name -> {str: str}")
    for name, data in metadata.items():
        if not isinstance(name, str) or not name:
            raise ParameterError("metadata name", name, "must be a non-empty str")
        if name in ("record", "record_end"):
            raise ParameterError("metadata name", name, "is written by the recorder itself")
        if not isinstance(data, Mapping):
            raise ParameterError(f"metadata[{name!r}]", type(data).__name__, "must be a mapping of str -> str")
        for key, value in data.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ParameterError(f"metadata[{name!r}][{key!r}]", value, "keys and values must be str")
        out[name] = dict(data)
    return out
