"""The service's ``sdo`` verb: one SDO read or write on a configured node, operator identity only (it is a
``cmd/`` key, which the cell's access control grants only to the operator), refused unless the job is in a
state without motion.

It runs in the command thread, never in the cycle: the transfer goes through ``Drivers.sdo_client``, whose
answers the cycle's ``read()`` hands over (a queue put), so the cycle keeps its cadence while the transfer
waits. Payload: ``{"op": "read"|"write", "node": 1..127, "index": 0..0xFFFF, "sub": 0..255, "type": T,
"value": V}`` (``value`` for a write, as text or a number; ``type`` one of ``ductpaint.drivers.sdo.TYPES``, needed for a
write, optional for a read: raw hex then).
"""

from __future__ import annotations

import json
from typing import Any

from ductpaint.drivers import DriveFault
from ductpaint.drivers import sdo as sdo_io
from ductpaint.drivers.errors import error_code_text

ALLOWED_STATES = ("idle", "stopped", "done", "fault")  # nothing moves and the drives are not enabled for a job
KEYS = ("op", "node", "index", "sub", "type", "value")
MAX_PAYLOAD = 512


def _int(args: dict[str, Any], key: str, lo: int, hi: int, default: int | None = None) -> int:
    v = args.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise DriveFault(f"sdo: {key!r} must be an integer {lo}..{hi}, got {json.dumps(v)[:40]}")
    return v


def parse(payload: bytes | None) -> tuple[str, sdo_io.Address, str | None, str | None]:
    raw = payload or b""
    if len(raw) > MAX_PAYLOAD:
        raise DriveFault(f"sdo: payload of {len(raw)} bytes; at most {MAX_PAYLOAD}")
    try:
        args = json.loads(raw.decode("utf-8")) if raw.strip() else {}
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DriveFault(f"sdo: payload is not valid JSON ({exc})") from None
    if not isinstance(args, dict):
        raise DriveFault("sdo: payload must be a JSON object")
    unknown = [k for k in args if k not in KEYS]
    if unknown:
        raise DriveFault(f"sdo: unknown key {unknown[0]!r} in the payload (keys: {', '.join(KEYS)})")
    op = args.get("op")
    if op not in ("read", "write"):
        raise DriveFault(f"sdo: 'op' must be \"read\" or \"write\", got {json.dumps(op)[:40]}")
    addr = sdo_io.Address(_int(args, "node", 1, 127), _int(args, "index", 0, 0xFFFF), _int(args, "sub", 0, 255, 0))
    typ = args.get("type")
    if typ is not None and typ not in sdo_io.TYPES:
        raise DriveFault(f"sdo: 'type' must be one of {', '.join(sdo_io.TYPES)}, got {json.dumps(typ)[:40]}")
    value = args.get("value")
    if op == "write":
        if typ is None or value is None or isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise DriveFault("sdo: a write needs 'type' and 'value' (text or a number)")
        value = str(value)
    elif value is not None:
        raise DriveFault("sdo: a read takes no 'value'")
    return op, addr, typ, value


def answer(drivers: Any, state: str, payload: bytes | None) -> tuple[bool, str | None, dict[str, Any]]:
    """(ok, error, extra) for the reply."""
    try:
        op, addr, typ, value = parse(payload)
    except DriveFault as exc:
        return False, str(exc), {}
    if state not in ALLOWED_STATES:
        return False, (f"sdo refused while the job is {state}: only in {', '.join(ALLOWED_STATES)} (disable or "
                       "stop the job first)"), {}
    try:
        with drivers.sdo_client(addr.node) as client:
            if op == "read":
                raw = sdo_io.read(client, addr)
                out = {"value": sdo_io.decode(raw, typ or ("u16" if addr.index == 0x603F else None)), "raw": raw.hex()}
                if addr.index == 0x603F:  # a drive's error code: in words, with the node's last EMCY
                    out["meaning"] = error_code_text(out["value"])
                    out["last_emcy"] = drivers.last_emcy.get(addr.node)
                return True, None, {"sdo": out}
            sdo_io.write(client, addr, sdo_io.encode(value, typ))
            return True, None, {"sdo": {"written": value}}
    except sdo_io.SdoRefused as exc:
        return False, str(exc), {"sdo": {"abort_code": exc.code}}
    except DriveFault as exc:
        return False, str(exc), {}
