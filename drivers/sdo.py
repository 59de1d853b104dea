"""SDO access for commissioning (``ductpaint sdo read|write``, the service's ``sdo`` verb): object addresses and
values parsed from text, typed encoding, aborts as code and meaning. The transfers use canopen's SDO client.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from canopen.objectdictionary import ODVariable
from canopen.sdo.client import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from ductpaint.drivers.errors import DriveFault, abort_text

# --type names -> (struct code or None for strings / raw bytes, CANopen data type index)
TYPES = {"u8": ("<B", 0x05), "u16": ("<H", 0x06), "u32": ("<I", 0x07), "u64": ("<Q", 0x1B), "i8": ("<b", 0x02),
         "i16": ("<h", 0x03), "i32": ("<i", 0x04), "i64": ("<q", 0x15), "f32": ("<f", 0x08), "str": (None, 0x09),
         "hex": (None, 0x0F)}
_TYPE_OF_INDEX = {code: name for name, (_, code) in TYPES.items()} | {0x01: "u8", 0x0A: "hex"}


@dataclass(frozen=True)
class Address:
    node: int
    index: int
    sub: int

    def __str__(self) -> str:
        return f"node {self.node} 0x{self.index:04X}:{self.sub:02X}"


class SdoRefused(DriveFault):
    """The device answered with an abort (``code``), or did not answer."""

    def __init__(self, text: str, code: int | None) -> None:
        super().__init__(text)
        self.code = code


def _int(text: str, what: str, lo: int, hi: int) -> int:
    try:
        v = int(text, 0) if not text.lower().startswith("0x") else int(text, 16)
    except ValueError:
        raise DriveFault(f"sdo: {what} {text!r} is not a number (decimal or 0x hex)") from None
    if not lo <= v <= hi:
        raise DriveFault(f"sdo: {what} {text} is outside {lo}..{hi} (0x{hi:X})")
    return v


def parse_address(node: str, obj: str) -> Address:
    """``NODE`` 1..127 and ``INDEX[:SUB]`` (hex with or without 0x: ``6041``, ``0x1018:2``)."""
    nid = _int(str(node), "node", 1, 127)
    index_text, _, sub_text = str(obj).partition(":")
    index = _int(index_text if index_text.lower().startswith("0x") else "0x" + index_text, "index", 0, 0xFFFF)
    sub = _int(sub_text, "sub-index", 0, 0xFF) if sub_text else 0
    return Address(nid, index, sub)


def type_name(var: ODVariable | None, given: str | None) -> str | None:
    if given is not None:
        if given not in TYPES:
            raise DriveFault(f"sdo: --type {given!r}: one of {', '.join(TYPES)}")
        return given
    return _TYPE_OF_INDEX.get(var.data_type) if var is not None else None


def encode(value: str, typ: str) -> bytes:
    code, _ = TYPES[typ]
    if typ == "str":
        return value.encode("latin-1", "replace")
    if typ == "hex":
        try:
            return bytes.fromhex(value.removeprefix("0x"))
        except ValueError:
            raise DriveFault(f"sdo: {value!r} is not hex bytes (e.g. 0a0b0c)") from None
    if typ == "f32":
        try:
            return struct.pack(code, float(value))
        except (ValueError, OverflowError):
            raise DriveFault(f"sdo: {value!r} is not a number for type f32") from None
    bits = struct.calcsize(code) * 8
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if typ.startswith("i") else (0, 2**bits - 1)
    return struct.pack(code, _int(value, f"value for type {typ}", lo, hi))


def decode(raw: bytes, typ: str | None) -> int | float | str:
    if typ == "str":
        return raw.decode("latin-1").rstrip("\0")
    if typ is None or typ == "hex":
        return raw.hex()
    code, _ = TYPES[typ]
    size = struct.calcsize(code)
    return struct.unpack(code, raw[:size].ljust(size, b"\0"))[0]


def _refused(what: str, exc: Exception) -> SdoRefused:
    if isinstance(exc, SdoAbortedError):
        return SdoRefused(f"{what}: SDO abort 0x{exc.code:08X}: {abort_text(exc.code)}", exc.code)
    return SdoRefused(f"{what}: no SDO answer ({exc}): is the node on the bus and not stopped?", None)


def read(client: SdoClient, addr: Address) -> bytes:
    try:
        return client.upload(addr.index, addr.sub)
    except (SdoAbortedError, SdoCommunicationError) as exc:
        raise _refused(f"reading {addr}", exc) from None


def write(client: SdoClient, addr: Address, data: bytes) -> None:
    try:
        client.download(addr.index, addr.sub, data)
    except (SdoAbortedError, SdoCommunicationError) as exc:
        raise _refused(f"writing {addr} = {data.hex()}", exc) from None
