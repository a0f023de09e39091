"""CRC-8 SAE J1850 as used by AUTOSAR E2E profile 1.

Parameters (CRC catalogue name CRC-8/SAE-J1850): width 8, poly 0x1D, init 0xFF, no
reflection, xor-out 0xFF; check value of b"123456789" is 0x4B.

The E2E CRC of a frame is computed over the data ID (2 bytes, little-endian: low byte first,
AUTOSAR profile 1 "both bytes") followed by the payload without the CRC byte. Since the data
ID of a message is fixed, :func:`crc8_start` folds it into a per-message start register once.
"""

from __future__ import annotations

from collections.abc import Iterable

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def _make_table(poly: int) -> tuple[int, ...]:
    """Byte-wise table: T[x] = register after shifting the byte x through the polynomial."""
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table(POLY)


def crc8_update(register: int, data: Iterable[int]) -> int:
    """Feed bytes into a CRC register (no final xor): reg = T[reg ^ byte] per byte."""
    for byte in data:
        register = TABLE[register ^ byte]
    return register


def crc8_sae_j1850(data: Iterable[int], register: int = INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (bytes or ints 0..255), final xor applied."""
    return crc8_update(register, data) ^ XOR_OUT


def data_id_bytes(data_id: int) -> bytes:
    """The 2 data-ID bytes the E2E CRC starts with: little-endian, low byte first."""
    return data_id.to_bytes(2, "little")


def crc8_start(data_id: int) -> int:
    """CRC register after the data ID, before the payload (no final xor)."""
    return crc8_update(INIT, data_id_bytes(data_id))


def e2e_crc(data_id: int, payload_without_crc: Iterable[int]) -> int:
    """E2E profile 1 CRC of a frame: CRC-8 SAE J1850 over data ID (LE) + payload."""
    return crc8_update(crc8_start(data_id), payload_without_crc) ^ XOR_OUT
