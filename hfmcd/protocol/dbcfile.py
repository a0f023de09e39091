"""Find, read and parse the protocol's DBC file with cantools.

The DBC ships inside the package (``hfmcd/protocol/hfmc.dbc``, kept byte-identical to
``dbc/hfmc.dbc`` of the checkout by a test), so an installed wheel finds it too.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools

from hfmcd.errors import ProtocolError

PACKAGED_DBC_NAME = "hfmc.dbc"


@dataclass(frozen=True, slots=True)
class DbcSource:
    """The text of a DBC, where it came from and its cantools database."""

    origin: str
    text: str
    database: Any   # cantools.database.can.Database

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()


def packaged_dbc_text() -> str:
    """Text of the DBC shipped inside the package."""
    return importlib.resources.files("hfmcd.protocol").joinpath(PACKAGED_DBC_NAME).read_text("utf-8")


def read_dbc(path: str | Path | None = None) -> DbcSource:
    """Read and parse a DBC file (None: the packaged one).

    Raises ProtocolError naming the file when it cannot be read, does not parse, or makes
    cantools warn (the protocol's DBC must load cleanly).
    """
    if path is None:
        origin = f"<package hfmcd.protocol>/{PACKAGED_DBC_NAME}"
        try:
            text = packaged_dbc_text()
        except OSError as exc:
            raise ProtocolError(f"{origin}: cannot read the packaged DBC: {exc}") from exc
    else:
        origin = str(path)
        try:
            text = Path(path).read_text("utf-8")
        except OSError as exc:
            raise ProtocolError(f"{origin}: cannot read the DBC: {exc.strerror or exc}") from exc
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"{origin}: the DBC is not UTF-8 text: {exc}") from exc
    return parse_dbc(text, origin)


# Warnings about the running code or the process, not about the DBC's text: a file the
# garbage collector closes during the parse (ResourceWarning), a library's deprecations.
_NOT_ABOUT_THE_DBC = (ResourceWarning, DeprecationWarning, PendingDeprecationWarning, ImportWarning)


def parse_dbc(text: str, origin: str = "<string>") -> DbcSource:
    """Parse DBC text strictly (cantools ``strict=True``; a warning about the DBC is an
    error, one about the process, say a ResourceWarning of an unrelated file, is passed on)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises several unrelated types on bad input
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ProtocolError(f"{origin}: not a valid DBC: {first}") from exc
    about_dbc = [w for w in caught if not issubclass(w.category, _NOT_ABOUT_THE_DBC)]
    for w in caught:
        if issubclass(w.category, _NOT_ABOUT_THE_DBC):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    if about_dbc:
        raise ProtocolError(f"{origin}: cantools warns: {about_dbc[0].message}")
    if not db.messages:
        raise ProtocolError(f"{origin}: the DBC defines no messages")
    return DbcSource(origin=origin, text=text, database=db)
