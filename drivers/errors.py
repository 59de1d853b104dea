"""The drivers' error family and the texts of CANopen error codes (EMCY, SDO abort)."""

from __future__ import annotations


class DriveFault(RuntimeError):
    """The bus, a node or a drive cannot do what was asked. The message names the node, joint and object."""


# CiA 301 / CiA 402 emergency error codes that drives report; canopen's table names only the classes.
_EMCY_CODES = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2310: "continuous over-current",
    0x2320: "short circuit at outputs",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4210: "excess temperature device",
    0x4310: "excess temperature drive",
    0x5530: "data storage (non-volatile memory) error",
    0x6010: "software reset (watchdog)",
    0x7305: "incremental sensor 1 fault",
    0x7500: "communication error",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard error or heartbeat error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8611: "following error",
    0x8612: "reference limit",
    0x9000: "external error",
    0xFF00: "device specific",
}

_CLASSES = {
    0x1: "Generic Error",
    0x2: "Current",
    0x3: "Voltage",
    0x4: "Temperature",
    0x5: "Device Hardware",
    0x6: "Device Software",
    0x7: "Additional Modules",
    0x8: "Monitoring",
    0x9: "External Error",
    0xF: "Additional Functions",
}
_REGISTER_BITS = (
    "generic",
    "current",
    "voltage",
    "temperature",
    "communication",
    "device profile",
    "reserved",
    "manufacturer",
)


def error_code_text(code: int) -> str:
    """The words for a CiA 402 error code (0x603F; the same code space as EMCY): ``continuous over-current
    (class Current)``."""
    from canopen.emcy import EmcyError  # here, not at the top: the CLI imports DriveFault without canopen

    name = _EMCY_CODES.get(code)
    cls = EmcyError(code, 0, b"", 0.0).get_desc() or _CLASSES.get(code >> 12, "")
    if code == 0:
        return "no error"
    return f"{name} (class {cls})" if name and cls else (name or (f"class {cls}" if cls else "unknown code"))


def emcy_text(code: int, register: int, data: bytes = b"") -> str:
    """``0x8611 following error (class Monitoring), register 0x21: generic, device profile``."""
    name = _EMCY_CODES.get(code)
    from canopen.emcy import EmcyError  # here, not at the top: the CLI imports DriveFault without canopen

    cls = EmcyError(code, register, data, 0.0).get_desc() or _CLASSES.get(code >> 12, "")
    what = (
        f"{name} (class {cls})" if name and cls else (name or (f"(class {cls})" if cls else "unknown code"))
    )
    bits = [n for i, n in enumerate(_REGISTER_BITS) if register >> i & 1]
    text = f"EMCY 0x{code:04X} {what}, error register 0x{register:02X}"
    if bits:
        text += f" ({', '.join(bits)})"
    if any(data):
        text += f", data {data.hex()}"
    return text


def abort_text(code: int) -> str:
    """The CiA 301 text of an SDO abort code, from canopen's table."""
    from canopen.sdo.exceptions import SdoAbortedError

    text = str(SdoAbortedError(code))
    _, _, desc = text.partition(", ")
    return desc or "unknown abort code"


# SocketCAN error frames (linux/can/error.h): class bits of the identifier, controller detail in data[1]
_ERR_CLASSES = ((0x001, "TX timeout"), (0x002, "lost arbitration"), (0x004, "controller problem"),
                (0x008, "protocol violation"), (0x010, "transceiver problem"), (0x020, "no ACK on transmission"),
                (0x040, "bus off"), (0x080, "bus error"), (0x100, "controller restarted"))
_ERR_CONTROLLER = ((0x01, "RX buffer overflow"), (0x02, "TX buffer overflow"), (0x04, "RX error warning"),
                   (0x08, "TX error warning"), (0x10, "RX error passive"), (0x20, "TX error passive"),
                   (0x40, "back to error active"))
ERR_BUS_OFF = 0x040


def can_error_text(can_id: int, data: bytes) -> str:
    """``bus off; controller problem (TX error passive)`` from a SocketCAN error frame."""
    parts = []
    for bit, name in _ERR_CLASSES:
        if can_id & bit:
            if bit == 0x004 and len(data) > 1:
                detail = [n for b, n in _ERR_CONTROLLER if data[1] & b]
                name += f" ({', '.join(detail)})" if detail else ""
            parts.append(name)
    return "; ".join(parts) or f"error frame 0x{can_id:08X}"
