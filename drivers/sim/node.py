"""A simulated CANopen node built from a device file: SDO server (canopen's LocalNode), NMT, heartbeat
producer and consumer, PDOs as configured through its own object dictionary, EMCY.

The node does not own a thread or a clock: ``SimCell`` hands it frames and the time. PDO mappings and COB-IDs
are read from the node's object dictionary (what the master wrote by SDO), so the simulator checks the
master's configuration instead of assuming it.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError

from ductpaint.drivers.busload import load_od

NMT_INITIALISING, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_TOO_LONG = 0x06040042
ABORT_VALUE_RANGE = 0x06090030
ABORT_WHILE_VALID = 0x08000022  # "data cannot be transferred because of the present device state"

Send = Callable[[int, bytes], None]


class _Tx:
    """What canopen's SdoServer needs of a network: ``send_message``."""

    def __init__(self, node: SimNode) -> None:
        self._node = node

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._node.send(can_id, bytes(data))


# struct codes of the CANopen basic types a PDO can carry (CiA 301 data type index -> code)
_STRUCT = {0x01: "B", 0x02: "b", 0x03: "h", 0x04: "i", 0x05: "B", 0x06: "H", 0x07: "I", 0x08: "f", 0x0F: "d",
           0x15: "q", 0x1B: "Q"}


class _Pdo:
    __slots__ = ("appliers", "cob_id", "entries", "fields", "getters", "setters", "size", "struct", "transmission",
                 "valid")

    def __init__(
        self, cob_id: int, valid: bool, transmission: int, entries: list[tuple[int, int, int]]
    ) -> None:
        self.cob_id = cob_id
        self.valid = valid
        self.transmission = transmission
        self.entries = entries  # (index, subindex, bytes)
        self.size = sum(e[2] for e in entries)
        self.struct: struct.Struct | None = None  # compiled by SimNode._compile for the common basic types
        self.fields: list[tuple[int, int, int, int]] = []  # (index, sub, byte offset, size) of non-dummies
        self.getters: list = []
        self.setters: list = []
        self.appliers: list = []  # (index, sub, start, end, setter) per non-dummy entry


class SimNode:
    """Common behaviour of simulated nodes. Subclasses add the application (drive, gun)."""

    def __init__(self, node_id: int, eds: Path, send: Send, name: str, master_id: int = 0x7F,
                 stored_heartbeat_ms: int | None = None) -> None:
        self.id = node_id
        # 0x1017 as saved in the node's non-volatile memory (0x1010 "store"): a node whose heartbeat runs from
        # its boot-up on, as many real drives ship; None: the device file's value
        self.name = name
        self.eds = eds
        self.stored_heartbeat_ms = stored_heartbeat_ms
        self._send = send
        self.master_id = master_id
        self.od = load_od(Path(eds), node_id)
        self.local = canopen.LocalNode(node_id, self.od)
        # NmtSlave would start a heartbeat thread on writes to 0x1017; the simulator makes its own heartbeats.
        self.local._write_callbacks.clear()
        self.local.sdo.network = _Tx(self)
        self.local.add_read_callback(self._on_read)
        self.local.add_write_callback(self._on_write)
        self.nmt = NMT_INITIALISING
        self.silent = False
        self.refusals: dict[tuple[int, int], int] = {}
        self.now = 0.0
        self._hb_period = 0.0
        self._next_hb: float | None = None
        self._consumer_s = 0.0
        self._master_seen: float | None = None  # consumer armed on the first master heartbeat
        self.master_lost = False
        self._pdo_dirty = True
        self._rpdos: list[_Pdo] = []
        self._tpdos: list[_Pdo] = []
        self._rpdo_by_cob: dict[int, list[_Pdo]] = {}  # valid RPDOs by COB-ID, in configuration order
        self._sync_tpdos: list[_Pdo] = []  # valid TPDOs sent on SYNCs (transmission type 1..240)
        self._latched: dict[_Pdo, bytes] = {}  # synchronous RPDOs received, applied at the next SYNC
        self._sync_count = 0
        self.emcy_sent: list[tuple[float, int, int]] = []

    # --- frames ---------------------------------------------------------------------------------------------

    def send(self, can_id: int, data: bytes) -> None:
        if not self.silent:
            self._send(can_id, data)

    def emcy(self, code: int, register: int, data: bytes = b"") -> None:
        self.emcy_sent.append((self.now, code, register))
        self.send(0x80 + self.id, struct.pack("<HB", code, register) + bytes(data[:5]).ljust(5, b"\0"))

    def boot(self, now: float) -> None:
        """Power-on or reset: the application and communication objects take their device-file values."""
        self.local.data_store.clear()
        self._reset_application()
        self._reset_communication(now)

    def _reset_communication(self, now: float) -> None:
        for index in [i for i in self.local.data_store if 0x1000 <= i < 0x2000]:
            del self.local.data_store[index]
        if self.stored_heartbeat_ms is not None and self.has(0x1017):
            self.local.data_store[0x1017] = {0: self._var(0x1017, 0).encode_raw(self.stored_heartbeat_ms)}
        self._pdo_dirty = True
        self.settings_changed()
        self._latched.clear()
        self.nmt = NMT_PRE_OPERATIONAL
        self._hb_period = self._value(0x1017, 0, 0) / 1000.0
        self._read_consumer()
        self._master_seen = None
        self.master_lost = False
        self.now = now
        self.send(0x700 + self.id, b"\x00")
        self._next_hb = now + self._hb_period if self._hb_period else None

    def _reset_application(self) -> None:
        """Subclasses reset their process state."""

    def settings_changed(self) -> None:
        """Subclasses drop what they cached from their object dictionary."""

    def rebase(self, now: float) -> None:
        """The clock changed (real time <-> lock-step): restart the timers at ``now``."""
        self.now = now
        if self._hb_period:
            self._next_hb = now
        if self._master_seen is not None:
            self._master_seen = now

    def on_nmt(self, command: int) -> None:
        if command == 0x01:
            self.nmt = NMT_OPERATIONAL
        elif command == 0x02:
            self.nmt = NMT_STOPPED
        elif command == 0x80:
            self.nmt = NMT_PRE_OPERATIONAL
        elif command == 0x81:
            self.boot(self.now)
        elif command == 0x82:
            self._reset_communication(self.now)

    def on_sdo(self, data: bytes) -> None:
        if self.nmt != NMT_STOPPED and len(data) == 8:
            self.local.sdo.on_request(0x600 + self.id, bytearray(data), self.now)
            self.after_sdo_write()
            self._pdo_dirty = True  # compiled getters and cached settings may be stale
            self.settings_changed()

    def on_guard(self) -> None:
        """A node guarding request (remote frame 0x700+id): the NMT state with the toggle bit (CiA 301)."""
        self._toggle = getattr(self, "_toggle", 0x80) ^ 0x80
        self.send(0x700 + self.id, bytes([self._toggle | self.nmt]))

    def on_master_heartbeat(self, data: bytes) -> None:
        if self._consumer_s > 0:
            self._master_seen = self.now
            if self.master_lost:
                self.master_lost = False

    def on_sync(self) -> None:
        if self.nmt != NMT_OPERATIONAL:
            return
        if self._pdo_dirty:
            self._refresh_pdos()
        self._sync_count = n = self._sync_count + 1
        latched = self._latched
        if latched:
            apply = self._apply_pdo
            for pdo, data in latched.items():
                apply(pdo, data)
            latched.clear()
        self.before_tpdo()
        if self.silent:
            return
        send = self._send
        for pdo in self._sync_tpdos:
            if n % pdo.transmission == 0:
                packer = pdo.struct
                if packer is not None:
                    send(pdo.cob_id, packer.pack(*[g() for g in pdo.getters]))
                else:
                    send(pdo.cob_id, self._pack_pdo(pdo))

    def before_tpdo(self) -> None:
        """Subclasses sample their feedback here (at the SYNC)."""

    def rpdo_ids(self) -> list[int]:
        self._refresh_pdos()
        return [p.cob_id for p in self._rpdos if p.valid]

    def on_rpdo(self, cob_id: int, data: bytes) -> None:
        if self.nmt != NMT_OPERATIONAL:
            return
        for pdo in self._rpdo_by_cob.get(cob_id, ()):  # the valid RPDOs of this COB-ID
            if len(data) < pdo.size:
                self.emcy(0x8210, 0x11)  # PDO not processed due to length error
                continue
            if pdo.transmission <= 240:
                latched = self._latched
                latched.pop(pdo, None)  # the newest frame of a PDO wins and is applied last
                latched[pdo] = bytes(data)
            else:
                self._apply_pdo(pdo, bytes(data))

    def tick(self, now: float) -> None:
        """Heartbeat production and consumption at ``now`` (after the frames of this step)."""
        self.now = now
        if self._next_hb is not None and now >= self._next_hb:
            self.send(0x700 + self.id, bytes([self.nmt]))
            self._next_hb = max(self._next_hb + self._hb_period, now - self._hb_period)
        if (
            self._consumer_s > 0
            and self._master_seen is not None
            and not self.master_lost
            and now - self._master_seen > self._consumer_s
        ):
            self.master_lost = True
            self.emcy(0x8130, 0x11)
            self.on_master_lost()

    def on_master_lost(self) -> None:
        """Subclasses react to the loss of the master's heartbeat."""

    # --- object dictionary ----------------------------------------------------------------------------------

    def _var(self, index: int, sub: int) -> ODVariable | None:
        if index not in self.od:
            return None
        obj = self.od[index]
        if isinstance(obj, ODVariable):
            return obj
        return obj.get(sub)

    def has(self, index: int, sub: int = 0) -> bool:
        return self._var(index, sub) is not None

    def value(self, index: int, sub: int = 0) -> int:
        """The value of an object as the node's SDO server would answer it (for tests and tools)."""
        return self._value(index, sub, 0)

    def _value(self, index: int, sub: int, default: int = 0) -> int:
        var = self._var(index, sub)
        if var is None:
            return default
        try:
            return var.decode_raw(self.local.get_data(index, sub))
        except SdoAbortedError:
            return default

    def _on_read(self, index: int, subindex: int, od: ODVariable):
        return self.read_live(index, subindex)

    def read_live(self, index: int, sub: int):
        """Subclasses return live process values (statusword, position...) or None."""
        return None

    def live_getter(self, index: int, sub: int):
        """A function of no arguments returning the live value of ``index:sub`` (what ``read_live`` returns),
        or None for a value kept in the object dictionary. Compiled into the TPDO packers; subclasses return
        direct accessors for their hot values."""
        if self.read_live(index, sub) is None:
            return None
        return lambda: self.read_live(index, sub)

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        code = self.refusals.get((index, subindex))
        if code is not None:
            raise SdoAbortedError(code)
        value = od.decode_raw(data)
        if 0x1400 <= index < 0x1C00:
            self._check_pdo_write(index, subindex, value)
            self._pdo_dirty = True
        elif index == 0x1017:
            self._hb_period = value / 1000.0
            self._next_hb = self.now + self._hb_period if value else None
        elif index == 0x1016:
            self._pending_consumer = (subindex, value)
        self.write_live(index, subindex, value)

    def write_live(self, index: int, sub: int, value) -> None:
        """Subclasses take process values written by SDO or PDO; raise SdoAbortedError to refuse."""

    def live_setter(self, index: int, sub: int):
        """A function of the value doing what ``write_live(index, sub, value)`` does (compiled into the RPDO
        appliers); subclasses return direct setters for their hot values."""
        return lambda value: self.write_live(index, sub, value)

    def after_sdo_write(self) -> None:
        if getattr(self, "_pending_consumer", None) is not None:
            self._pending_consumer = None
            self._read_consumer()

    def _read_consumer(self) -> None:
        self._consumer_s = 0.0
        if 0x1016 not in self.od:
            return
        n = self._value(0x1016, 0, 0)
        for sub in range(1, n + 1):
            v = self._value(0x1016, sub, 0)
            if (v >> 16) & 0x7F == self.master_id and v & 0xFFFF:
                self._consumer_s = (v & 0xFFFF) / 1000.0

    def _check_pdo_write(self, index: int, sub: int, value: int) -> None:
        if not (0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00):
            return
        comm = index - 0x200
        # a mapping may change only while its PDO is disabled (CiA 301)
        if not self._value(comm, 1, 0) & 0x80000000:
            raise SdoAbortedError(ABORT_WHILE_VALID)
        if sub == 0:
            total = 0
            for k in range(1, value + 1):
                e = self._value(index, k, 0)
                self._check_entry(e)
                total += e & 0xFF
            if total > 64:
                raise SdoAbortedError(ABORT_PDO_TOO_LONG)
        else:
            self._check_entry(value)

    def _check_entry(self, entry: int) -> None:
        if entry == 0:
            return
        index, sub, bits = entry >> 16, entry >> 8 & 0xFF, entry & 0xFF
        if bits % 8:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        if index <= 7:
            if f"Dummy{index:04d}" not in self.od:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)
            return
        var = self._var(index, sub)
        if var is None or not var.pdo_mappable or len(var) != bits:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)

    def _refresh_pdos(self) -> None:
        if not self._pdo_dirty:
            return
        self._pdo_dirty = False
        self._rpdos = self._read_pdos(0x1400)
        self._tpdos = self._read_pdos(0x1800)
        self._sync_tpdos = [p for p in self._tpdos if p.valid and 1 <= p.transmission <= 240]
        self._rpdo_by_cob = {}
        for p in self._rpdos:
            if p.valid:
                self._rpdo_by_cob.setdefault(p.cob_id, []).append(p)

    def _read_pdos(self, base: int) -> list[_Pdo]:
        out = []
        for k in range(512):
            comm = base + k
            if comm not in self.od:
                if k >= 4:
                    break
                continue
            cob = self._value(comm, 1, 0x80000000)
            trans = self._value(comm, 2, 0xFF)
            entries = []
            for s in range(1, self._value(comm + 0x200, 0, 0) + 1):
                e = self._value(comm + 0x200, s, 0)
                entries.append((e >> 16, e >> 8 & 0xFF, (e & 0xFF) // 8))
            pdo = _Pdo(cob & 0x7FF, not cob & 0x80000000, trans, entries)
            self._compile(pdo)
            out.append(pdo)
        return out

    def _compile(self, pdo: _Pdo) -> None:
        """A struct for the mapping and a getter per entry (live process values read directly)."""
        fmt, pos = "<", 0
        for index, sub, size in pdo.entries:
            if index <= 7:
                fmt += f"{size}x"
            else:
                var = self._var(index, sub)
                code = _STRUCT.get(var.data_type) if var is not None else None
                if code is None or struct.calcsize(code) != size:
                    pdo.struct = None
                    return
                fmt += code
                pdo.fields.append((index, sub, pos, size))
                pdo.setters.append(self.live_setter(index, sub))
                live = self.live_getter(index, sub)
                if live is not None:
                    pdo.getters.append(live)
                else:
                    pdo.getters.append(lambda i=index, s=sub, v=var: v.decode_raw(self.local.get_data(i, s)))
            pos += size
        pdo.struct = struct.Struct(fmt)
        pdo.appliers = [(i, s, p, p + n, f) for (i, s, p, n), f in zip(pdo.fields, pdo.setters, strict=True)]

    def _pack_pdo(self, pdo: _Pdo) -> bytes:
        if pdo.struct is not None:
            return pdo.struct.pack(*[g() for g in pdo.getters])
        out = bytearray()
        for index, sub, size in pdo.entries:
            if index <= 7:
                out += bytes(size)
            else:
                out += self.local.get_data(index, sub)[:size].ljust(size, b"\0")
        return bytes(out)

    def _apply_pdo(self, pdo: _Pdo, data: bytes) -> None:
        if pdo.struct is not None:
            store = self.local.data_store
            for (index, sub, start, end, setter), value in zip(pdo.appliers, pdo.struct.unpack_from(data), strict=True):
                entry = store.get(index)
                if entry is None:
                    entry = store[index] = {}
                entry[sub] = data[start:end]
                setter(value)
            return
        pos = 0
        for index, sub, size in pdo.entries:
            chunk = data[pos : pos + size]
            pos += size
            if index <= 7:
                continue
            var = self._var(index, sub)
            self.local.data_store.setdefault(index, {})[sub] = chunk
            self.write_live(index, sub, var.decode_raw(chunk))
