"""Writes the device files that ship with ductpaint: ``python -m ductpaint.drivers.eds.generate``.

``ductpaint_drive.eds``: the reference CiA 402 servo drive (CSP, interpolated position and homing, heartbeat consumer,
0x6007 abort connection option, 0x605A quick-stop option, Dummy0007 mapping allowed).
``ductpaint_gun.eds``: the spray-gun I/O node in the CiA 401 style (digital output 0x6200 bit 0 = gun on,
analog output 0x6411 = flux setpoint, error mode/value outputs 0x6206/0x6207 that close the gun on a
communication error).

The files are built as canopen object dictionaries and written by canopen's exporter, so they are exactly what
``canopen.import_od`` reads back.
"""

from __future__ import annotations

from pathlib import Path

from canopen import ObjectDictionary, export_od
from canopen.objectdictionary import ODArray, ODRecord, ODVariable
from canopen.objectdictionary.datatypes import (
    INTEGER8,
    INTEGER16,
    INTEGER32,
    UNSIGNED8,
    UNSIGNED16,
    UNSIGNED32,
    VISIBLE_STRING,
)

HERE = Path(__file__).resolve().parent


def _var(name, index, sub, dtype, access, default=None, mappable=False, default_raw=None):
    v = ODVariable(name, index, sub)
    v.data_type = dtype
    v.access_type = access
    v.pdo_mappable = mappable
    if default_raw is not None:
        v.default_raw = default_raw
    elif default is not None:
        v.default = default
        v.default_raw = f"0x{default:X}" if isinstance(default, int) and default >= 0 else str(default)
    return v


def _group(cls, name, index, entries):
    g = cls(name, index)
    g.add_member(_var("Highest sub-index supported", index, 0, UNSIGNED8, "ro", len(entries)))
    for i, (n, dtype, access, default, mappable) in enumerate(entries, start=1):
        raw = default if isinstance(default, str) else None
        g.add_member(_var(n, index, i, dtype, access, None if raw else default, mappable, raw))
    return g


def _communication(od: ObjectDictionary, device_type: int, name: str, product: int) -> None:
    od.add_object(_var("Device type", 0x1000, 0, UNSIGNED32, "ro", device_type))
    od.add_object(_var("Error register", 0x1001, 0, UNSIGNED8, "ro", 0, mappable=True))
    od.add_object(_var("COB-ID SYNC", 0x1005, 0, UNSIGNED32, "rw", 0x80))
    od.add_object(_var("Manufacturer device name", 0x1008, 0, VISIBLE_STRING, "const", default_raw=name))
    od.add_object(_var("COB-ID EMCY", 0x1014, 0, UNSIGNED32, "ro", default_raw="$NODEID+0x80"))
    od.add_object(
        _group(
            ODArray,
            "Consumer heartbeat time",
            0x1016,
            [(f"Consumer heartbeat time {i}", UNSIGNED32, "rw", 0, False) for i in (1, 2)],
        )
    )
    od.add_object(_var("Producer heartbeat time", 0x1017, 0, UNSIGNED16, "rw", 0))
    od.add_object(
        _group(
            ODRecord,
            "Identity object",
            0x1018,
            [
                ("Vendor-ID", UNSIGNED32, "ro", 0x00000DC7, False),
                ("Product code", UNSIGNED32, "ro", product, False),
                ("Revision number", UNSIGNED32, "ro", 0x00010000, False),
                ("Serial number", UNSIGNED32, "ro", 0, False),
            ],
        )
    )


def _pdo(od: ObjectDictionary, rx: bool, n: int, cob_ids: list[str], mapping: list[list[int]]) -> None:
    comm, mapp = (0x1400, 0x1600) if rx else (0x1800, 0x1A00)
    kind = "Receive" if rx else "Transmit"
    for k in range(n):
        entries = [
            ("COB-ID used by PDO", UNSIGNED32, "rw", cob_ids[k], False),
            ("Transmission type", UNSIGNED8, "rw", 0xFF if rx else 0x01, False),
        ]
        if not rx:
            entries += [
                ("Inhibit time", UNSIGNED16, "rw", 0, False),
                ("Reserved", UNSIGNED8, "rw", 0, False),
                ("Event timer", UNSIGNED16, "rw", 0, False),
            ]
        od.add_object(_group(ODRecord, f"{kind} PDO communication parameter {k + 1}", comm + k, entries))
        m = mapping[k] if k < len(mapping) else []
        rec = ODRecord(f"{kind} PDO mapping parameter {k + 1}", mapp + k)
        rec.add_member(_var("Number of mapped objects", mapp + k, 0, UNSIGNED8, "rw", len(m)))
        for s in range(1, 9):
            rec.add_member(
                _var(f"Mapped object {s}", mapp + k, s, UNSIGNED32, "rw", m[s - 1] if s <= len(m) else 0)
            )
        od.add_object(rec)


def _dummies(od: ObjectDictionary) -> None:
    for i, dtype in (
        (2, INTEGER8),
        (3, INTEGER16),
        (4, INTEGER32),
        (5, UNSIGNED8),
        (6, UNSIGNED16),
        (7, UNSIGNED32),
    ):
        v = ODVariable(f"Dummy{i:04d}", i, 0)
        v.data_type = dtype
        v.access_type = "const"
        od.add_object(v)


def drive_od() -> ObjectDictionary:
    od = ObjectDictionary()
    od.device_information.vendor_name = "ductpaint"
    od.device_information.product_name = "ductpaint reference servo drive"
    od.device_information.nr_of_RXPDO = 4
    od.device_information.nr_of_TXPDO = 4
    od.device_information.simple_boot_up_slave = True
    od.device_information.granularity = 8
    od.device_information.allowed_baudrates = {125e3, 250e3, 500e3, 1000e3}
    _communication(od, 0x00020192, "ductpaint servo", 0x402)
    _pdo(
        od,
        True,
        4,
        ["$NODEID+0x200", "$NODEID+0x80000300", "$NODEID+0x80000400", "$NODEID+0x80000500"],
        [[0x607A0020, 0x60400010], [0x60400010]],
    )
    _pdo(
        od,
        False,
        4,
        ["$NODEID+0x180", "$NODEID+0x80000280", "$NODEID+0x80000380", "$NODEID+0x80000480"],
        [[0x60640020, 0x60410010], [0x60610008]],
    )
    od.add_object(_var("Abort connection option code", 0x6007, 0, INTEGER16, "rw", 1))
    od.add_object(_var("Error code", 0x603F, 0, UNSIGNED16, "ro", 0, mappable=True))
    od.add_object(_var("Controlword", 0x6040, 0, UNSIGNED16, "rw", 0, mappable=True))
    od.add_object(_var("Statusword", 0x6041, 0, UNSIGNED16, "ro", 0, mappable=True))
    od.add_object(_var("Quick stop option code", 0x605A, 0, INTEGER16, "rw", 2))
    od.add_object(_var("Modes of operation", 0x6060, 0, INTEGER8, "rw", 0, mappable=True))
    od.add_object(_var("Modes of operation display", 0x6061, 0, INTEGER8, "ro", 0, mappable=True))
    od.add_object(_var("Position actual value", 0x6064, 0, INTEGER32, "ro", 0, mappable=True))
    od.add_object(_var("Following error window", 0x6065, 0, UNSIGNED32, "rw", 0xFFFFFFFF))
    od.add_object(_var("Following error time out", 0x6066, 0, UNSIGNED16, "rw", 0))
    od.add_object(_var("Target position", 0x607A, 0, INTEGER32, "rw", 0, mappable=True))
    od.add_object(_var("Home offset", 0x607C, 0, INTEGER32, "rw", 0))
    od.add_object(_var("Homing method", 0x6098, 0, INTEGER8, "rw", 0))
    od.add_object(
        _group(
            ODArray,
            "Homing speeds",
            0x6099,
            [("Speed during search for switch", UNSIGNED32, "rw", 0, False),
             ("Speed during search for zero", UNSIGNED32, "rw", 0, False)],
        )
    )
    od.add_object(_var("Homing acceleration", 0x609A, 0, UNSIGNED32, "rw", 0))
    od.add_object(
        _group(
            ODArray,
            "Software position limit",
            0x607D,
            [
                ("Min position limit", INTEGER32, "rw", "-2147483648", False),
                ("Max position limit", INTEGER32, "rw", "2147483647", False),
            ],
        )
    )
    od.add_object(
        _group(
            ODArray,
            "Interpolation data record",
            0x60C1,
            [("Interpolation data record setpoint 1", INTEGER32, "rw", 0, True)],
        )
    )
    od.add_object(
        _group(
            ODRecord,
            "Interpolation time period",
            0x60C2,
            [
                ("Interpolation time period value", UNSIGNED8, "rw", 4, False),
                ("Interpolation time index", INTEGER8, "rw", "-3", False),
            ],
        )
    )
    od.add_object(_var("Following error actual value", 0x60F4, 0, INTEGER32, "ro", 0, mappable=True))
    # 0xE0: homing (bit 5), interpolated position (bit 6), cyclic synchronous position (bit 7): exactly the
    # modes the simulated drive does (it answers 0x6502 with the file's bits it implements, ductpaint.drivers.sim.drive)
    od.add_object(_var("Supported drive modes", 0x6502, 0, UNSIGNED32, "ro", 0x000000E0))
    _dummies(od)
    return od


def gun_od() -> ObjectDictionary:
    od = ObjectDictionary()
    od.device_information.vendor_name = "ductpaint"
    od.device_information.product_name = "ductpaint spray-gun I/O node"
    od.device_information.nr_of_RXPDO = 2
    od.device_information.nr_of_TXPDO = 1
    od.device_information.simple_boot_up_slave = True
    od.device_information.granularity = 8
    od.device_information.allowed_baudrates = {125e3, 250e3, 500e3, 1000e3}
    _communication(od, 0x000F0191, "ductpaint spray gun", 0x401)
    _pdo(od, True, 2, ["$NODEID+0x200", "$NODEID+0x80000300"], [[0x62000108, 0x64110110]])
    _pdo(od, False, 1, ["$NODEID+0x80000180"], [[0x60000108]])
    od.add_object(
        _group(ODArray, "Read input 8-bit", 0x6000, [("Read input 1h-8h", UNSIGNED8, "ro", 0, True)])
    )
    od.add_object(
        _group(
            ODArray,
            "Write output 8-bit",
            0x6200,
            [("Write output 1h-8h (bit 0: gun on)", UNSIGNED8, "rw", 0, True)],
        )
    )
    od.add_object(
        _group(
            ODArray,
            "Error mode output 8-bit",
            0x6206,
            [("Error mode output 1h-8h", UNSIGNED8, "rw", 0xFF, False)],
        )
    )
    od.add_object(
        _group(
            ODArray,
            "Error value output 8-bit",
            0x6207,
            [("Error value output 1h-8h", UNSIGNED8, "rw", 0, False)],
        )
    )
    od.add_object(
        _group(
            ODArray,
            "Write analogue output 16-bit",
            0x6411,
            [("Write analogue output 1 (flux setpoint, 32767 = flux_max)", INTEGER16, "rw", 0, True)],
        )
    )
    _dummies(od)
    return od


def main() -> None:
    for od, name in ((drive_od(), "ductpaint_drive.eds"), (gun_od(), "ductpaint_gun.eds")):
        export_od(od, str(HERE / name), doc_type="eds")
        print(HERE / name)


if __name__ == "__main__":
    main()
