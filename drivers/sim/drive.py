"""A simulated CiA 402 servo drive: device state machine, cyclic synchronous position (8) and interpolated
position (7) following with a second-order lag, software position limits, following-error detection, quick
stop, the heartbeat-consumer reaction of 0x6007 and EMCY on faults. Positions are in counts.

The axis follows its target as a critically damped second-order system with natural frequency ``omega``
(rad/s): e(t) = (e0 + (v0 + omega e0) t) exp(-omega t), e = position - target, integrated exactly between
frames. At a constant velocity v the lag is 2 v / omega.
"""

from __future__ import annotations

import math
from pathlib import Path

from canopen.sdo.exceptions import SdoAbortedError

from ductpaint.drivers import cia402
from ductpaint.drivers.sim.node import ABORT_VALUE_RANGE, SimNode

SW_MASKED = {
    cia402.NOT_READY: 0x0000,
    cia402.SWITCH_ON_DISABLED: 0x0040,
    cia402.READY: 0x0021,
    cia402.SWITCHED_ON: 0x0023,
    cia402.OPERATION_ENABLED: 0x0027,
    cia402.QUICK_STOP_ACTIVE: 0x0007,
    cia402.FAULT_REACTION: 0x000F,
    cia402.FAULT: 0x0008,
}


def _sw_base(state: str) -> int:
    """The statusword bits that follow from the device state alone."""
    sw = SW_MASKED[state] | cia402.SW_REMOTE
    if state in (cia402.READY, cia402.SWITCHED_ON, cia402.OPERATION_ENABLED, cia402.FAULT_REACTION,
                 cia402.QUICK_STOP_ACTIVE):
        sw |= cia402.SW_VOLTAGE_ENABLED
    if state != cia402.QUICK_STOP_ACTIVE and state not in (cia402.SWITCH_ON_DISABLED, cia402.NOT_READY,
                                                           cia402.FAULT):
        sw |= cia402.SW_QUICK_STOP
    return sw


_SW_BASE = {state: _sw_base(state) for state in SW_MASKED}
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_HEARTBEAT = 0x8130
STANDSTILL = 100.0  # counts/s below which a stopping axis counts as at rest
# 0x6502 bits of the modes of operation the simulated drive does: it answers 0x6502 with the device file's
# bits and these, so it never advertises a mode it cannot run (profile position, velocity... it has none)
MODE_HOMING = 6
MODE_BITS = {MODE_HOMING: 0x20, cia402.MODE_IP: 0x40, cia402.MODE_CSP: 0x80}
# homing methods the simulation does (CiA 402): 17/18 negative/positive limit switch, 33/34 index pulse below /
# above, 35 and 37 the current position; the switch and an index pulse are at the drive's ``true_zero``
HOMING_METHODS = (17, 18, 33, 34, 35, 37)
INDEX_PITCH = 10_000  # counts between index pulses (one per motor revolution)
SW_HOMING_ATTAINED = 1 << 12
SW_HOMING_ERROR = 1 << 13
IMPLEMENTED_MODES = sum(MODE_BITS.values())


class SimDrive(SimNode):
    def __init__(
        self,
        node_id: int,
        eds: Path,
        send,
        name: str,
        master_id: int = 0x7F,
        omega: float = 2 * math.pi * 50.0,
        initial_counts: int = 0,
        stored_heartbeat_ms: int | None = None,
        true_zero: int = 0,
    ) -> None:
        self.omega = omega
        self.initial_counts = initial_counts
        # where the physical reference (home switch edge, an index pulse) is, in the counts the drive reports
        # after power-on: an incremental encoder starts wherever it is; homing shifts the counts so that the
        # reference reads the home offset 0x607C. Until then the reported position is off by the difference.
        self.true_zero = true_zero
        super().__init__(node_id, eds, send, name, master_id, stored_heartbeat_ms)
        self.frozen: int | None = None  # reported position while feedback is frozen
        self._reset_application()

    def settings_changed(self) -> None:
        self._settings = None  # (0x6065 window, 0x607D limits), read again at the next SYNC

    def _reset_application(self) -> None:
        self._settings = None
        self.state = cia402.SWITCH_ON_DISABLED
        self.pos = float(getattr(self, "pos", self.initial_counts))
        self.vel = 0.0
        self.target = self.pos
        self.demand = self.pos  # target in effect (after limits)
        self.controlword = 0
        self.mode = 0
        self.error_code = 0
        self.limit_active = False
        self.following_error = False
        self.ip_active = False
        self.homing: tuple[float, float] | None = None  # (reference to reach, speed counts/s) while homing
        self.homed = False
        self.homing_error = False

    # --- process values ---------------------------------------------------------------------------------

    @property
    def statusword(self) -> int:
        sw = _SW_BASE[self.state]
        if self.limit_active:
            sw |= cia402.SW_INTERNAL_LIMIT
        if self.following_error:
            sw |= cia402.SW_FOLLOWING_ERROR
        if self.mode == MODE_HOMING:  # bit 10 target reached (halted or done), 12 attained, 13 error
            if self.homing is None:
                sw |= cia402.SW_TARGET_REACHED
            if self.homed and self.homing is None:
                sw |= SW_HOMING_ATTAINED
            if self.homing_error:
                sw |= SW_HOMING_ERROR
            return sw
        if self.state == cia402.OPERATION_ENABLED and (self.mode == cia402.MODE_CSP or self.ip_active):
            sw |= cia402.SW_OP_MODE_12
        if abs(self.pos - self.demand) < 2 and abs(self.vel) < 50:
            sw |= cia402.SW_TARGET_REACHED
        return sw

    @property
    def reported_position(self) -> int:
        return self.frozen if self.frozen is not None else round(self.pos)

    def read_live(self, index: int, sub: int):
        if index == 0x6041:
            return self.statusword
        if index == 0x6064:
            return max(-(2**31), min(2**31 - 1, self.reported_position))
        if index == 0x6061:
            return self.mode
        if index == 0x60F4:
            return round(self.demand - self.pos)
        if index == 0x603F:
            return self.error_code
        if index == 0x6502:
            return self.supported_modes
        if index == 0x1001:
            return 0x01 if self.state in (cia402.FAULT, cia402.FAULT_REACTION) else 0
        return None

    def live_getter(self, index: int, sub: int):
        if index == 0x6041:
            return type(self).statusword.fget.__get__(self)
        if index == 0x6064:
            return self._position_actual
        return super().live_getter(index, sub)

    def live_setter(self, index: int, sub: int):
        if index == 0x6040:
            return self._controlword
        if index == 0x607A:
            return self._target_csp
        if index == 0x60C1 and sub == 1:
            return self._target_ip
        return super().live_setter(index, sub)

    def _target_csp(self, value) -> None:  # write_live(0x607A, 0, value)
        if self.mode == cia402.MODE_CSP:
            self.target = float(value)

    def _target_ip(self, value) -> None:  # write_live(0x60C1, 1, value)
        if self.mode == cia402.MODE_IP:
            self.target = float(value)

    def _position_actual(self) -> int:
        p = self.frozen if self.frozen is not None else round(self.pos)
        return -(2**31) if p < -(2**31) else (2**31 - 1 if p > 2**31 - 1 else p)

    @property
    def supported_modes(self) -> int:
        """0x6502 as the drive answers it: the device file's modes that the simulation implements."""
        var = self._var(0x6502, 0)  # read-only: the device file's value (the SDO read comes back here)
        if var is None:
            return IMPLEMENTED_MODES
        return (var.value if var.value is not None else var.default or 0) & IMPLEMENTED_MODES

    def write_live(self, index: int, sub: int, value) -> None:
        if index == 0x6060:
            # 0: no mode (the value after a reset); otherwise one the drive advertises in 0x6502
            if value != 0 and not self.supported_modes & MODE_BITS.get(value, 0):
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.mode = value
        elif index == 0x6040:
            self._controlword(value)
        elif (index == 0x607A and self.mode == cia402.MODE_CSP) or (
            index == 0x60C1 and sub == 1 and self.mode == cia402.MODE_IP
        ):
            self.target = float(value)

    # --- device state machine (CiA 402 figure 4) --------------------------------------------------------

    def _controlword(self, cw: int) -> None:
        old = self.controlword
        s = self.state
        if cw == old and s == cia402.OPERATION_ENABLED:
            return  # every cycle's RPDO repeats the controlword: nothing changes
        self.controlword = cw
        if s == cia402.FAULT:
            if cw & 0x80 and not old & 0x80:
                self.state = cia402.SWITCH_ON_DISABLED
                self.following_error = False
                self.error_code = 0
                self.emcy(0x0000, 0x00)
            return
        if s == cia402.FAULT_REACTION:
            return
        if cw & 0x02 == 0:  # disable voltage
            self.state = cia402.SWITCH_ON_DISABLED
        elif cw & 0x06 == 0x02:  # quick stop
            if s == cia402.OPERATION_ENABLED:
                self._start_quick_stop()
            elif s in (cia402.READY, cia402.SWITCHED_ON):
                self.state = cia402.SWITCH_ON_DISABLED
        elif cw & 0x0F == 0x06:  # shutdown
            if s in (cia402.SWITCH_ON_DISABLED, cia402.SWITCHED_ON, cia402.OPERATION_ENABLED):
                self.state = cia402.READY
        elif cw & 0x0F == 0x07:  # switch on / disable operation
            if s in (cia402.READY, cia402.OPERATION_ENABLED):
                self.state = cia402.SWITCHED_ON
        elif cw & 0x0F == 0x0F and s in (cia402.SWITCHED_ON, cia402.QUICK_STOP_ACTIVE):  # enable operation
            # in every mode 0x6060 accepts; in mode 0 (none) the drive holds the position it enables at
            self.state = cia402.OPERATION_ENABLED
            self.demand = self.pos
        self.ip_active = bool(cw & 0x10) and self.state == cia402.OPERATION_ENABLED
        if self.mode == MODE_HOMING:
            if self.state != cia402.OPERATION_ENABLED or not cw & 0x10:
                self.homing = None  # bit 4 low or the drive left operation enabled: homing interrupted
            elif not old & 0x10 or s != cia402.OPERATION_ENABLED:
                self._start_homing()

    def _start_homing(self) -> None:
        """Bit 4 rising in homing mode: find the reference with the configured method (0x6098, speeds 0x6099)."""
        method = self._value(0x6098, 0, 0) if self.has(0x6098) else 0
        self.homed = self.homing_error = False
        if method not in HOMING_METHODS:
            self.homing_error = True
            return
        if method in (35, 37):
            self._set_home(self.pos)
            return
        if method in (17, 18):
            ref, speed = float(self.true_zero), self._value(0x6099, 1, 0)
        else:  # the index pulse at or below (33) / above (34) the current position
            k = math.floor((self.pos - self.true_zero) / INDEX_PITCH) + (method == 34)
            ref, speed = float(self.true_zero + k * INDEX_PITCH), self._value(0x6099, 2, 0)
        if speed <= 0:
            self.homing_error = True
            return
        self.homing = (ref, float(speed))

    def _set_home(self, ref: float) -> None:
        """The reference now reads the home offset: every count the drive holds moves by the same shift."""
        shift = self._value(0x607C, 0, 0) - ref
        self.pos += shift
        self.demand += shift
        self.target += shift
        self.true_zero += round(shift)
        self.homing = None
        self.homed = True

    def _start_quick_stop(self) -> None:
        """As 0x605A says (CiA 402): 0 disables the drive function at once; 1 and 5 stop on the slow-down ramp
        (modelled as twice the quick-stop distance, v (1 + omega t) exp(-omega t)); 2 and 6 on the quick-stop
        ramp; the current- and voltage-limit stops (3, 4, 7, 8) as on the quick-stop ramp. At rest, 1..4 go
        to switch on disabled and 5..8 stay in quick stop active (see ``advance``)."""
        option = self._value(0x605A, 0, 2) if self.has(0x605A) else 2
        if option == 0:
            self.state = cia402.SWITCH_ON_DISABLED
            return
        self.state = cia402.QUICK_STOP_ACTIVE
        ramp = 2.0 if option in (1, 5) else 1.0
        self.demand = self.pos + ramp * self.vel / self.omega  # the ramp: come to rest just ahead

    def fault(self, code: int, register: int = 0x01) -> None:
        if self.state in (cia402.FAULT, cia402.FAULT_REACTION):
            return
        self.error_code = code
        self.state = cia402.FAULT_REACTION
        self.demand = self.pos + self.vel / self.omega
        self.emcy(code, register)

    def on_master_lost(self) -> None:
        option = self._value(0x6007, 0, 1) if self.has(0x6007) else 1  # without 0x6007: fault
        if option == 1:
            self.fault(EMCY_HEARTBEAT, 0x11)
        elif option == 2:
            self.state = cia402.SWITCH_ON_DISABLED
        elif option == 3 and self.state == cia402.OPERATION_ENABLED:
            self._start_quick_stop()

    # --- dynamics -----------------------------------------------------------------------------------------

    def advance(self, now: float) -> None:
        dt = now - self.now
        if dt <= 0:
            return
        moving = self.state in (cia402.OPERATION_ENABLED, cia402.QUICK_STOP_ACTIVE, cia402.FAULT_REACTION)
        if moving:
            w = self.omega
            e0 = self.pos - self.demand
            b = self.vel + w * e0
            k = math.exp(-w * dt)
            self.pos = self.demand + (e0 + b * dt) * k
            self.vel = (self.vel - w * b * dt) * k
        else:
            self.vel = 0.0
        self.now = now
        if self.homing is not None and self.state == cia402.OPERATION_ENABLED:
            ref, speed = self.homing
            step = speed * dt
            if abs(ref - self.demand) <= step:
                self.demand = ref
                if abs(self.pos - ref) < 2:
                    self._set_home(ref)
            else:
                self.demand += math.copysign(step, ref - self.demand)
        if self.state == cia402.FAULT_REACTION and abs(self.vel) < STANDSTILL:
            self.state = cia402.FAULT
        if self.state == cia402.QUICK_STOP_ACTIVE and abs(self.vel) < STANDSTILL:
            option = self._value(0x605A, 0, 2) if self.has(0x605A) else 2
            if option in (0, 1, 2, 3, 4):
                self.state = cia402.SWITCH_ON_DISABLED

    def before_tpdo(self) -> None:
        """At the SYNC: check the following error against the demand of the last cycle, take the new target
        (within the software limits)."""
        if self.state != cia402.OPERATION_ENABLED or self.mode not in (cia402.MODE_CSP, cia402.MODE_IP):
            return  # no mode or homing: the drive runs its own demand, no setpoint to take
        if self.mode == cia402.MODE_IP and not self.ip_active:
            return
        if self._settings is None:
            window = self._value(0x6065, 0, 0xFFFFFFFF) if self.has(0x6065) else 0xFFFFFFFF
            self._settings = (window, self._limits())
        window, (lo, hi) = self._settings
        if window != 0xFFFFFFFF and abs(self.demand - self.pos) > window:
            self.following_error = True
            self.fault(EMCY_FOLLOWING_ERROR, 0x21)
            return
        target = self.target
        self.limit_active = not lo <= target <= hi
        self.demand = min(max(target, lo), hi)

    def _limits(self) -> tuple[float, float]:
        if not (self.has(0x607D, 1) and self.has(0x607D, 2)):
            return -math.inf, math.inf
        lo, hi = self._value(0x607D, 1, -(2**31)), self._value(0x607D, 2, 2**31 - 1)
        if lo == 0 and hi == 0:
            return -math.inf, math.inf
        return float(lo), float(hi)
