"""The CiA 402 drive state machine, seen from the master: statusword -> state, request -> next controlword.

The master never waits for a drive: each cycle it decodes the statusword the drive sent at the last SYNC and
emits the one controlword that moves the axis a step toward what was asked (enable, disable, quick stop, fault
reset). Target position equals the actual position until the drive reports *operation enabled*, so enabling
never makes the axis jump.
"""

from __future__ import annotations

from dataclasses import dataclass

# Statusword bits (CiA 402, 0x6041)
SW_READY = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OP_MODE_12 = 1 << 12  # CSP: drive follows the target; IP: interpolation active
SW_FOLLOWING_ERROR = 1 << 13
SW_HOMING_ATTAINED = 1 << 12  # in homing mode (6)
SW_HOMING_ERROR = 1 << 13  # in homing mode (6)

# Controlword commands (0x6040)
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080
CW_IP_ENABLE = 0x0010  # bit 4 in interpolated position mode: interpolation active
CW_HOMING_START = 0x0010  # bit 4 in homing mode: homing operation start (on its rising edge)

NOT_READY = "not_ready_to_switch_on"
SWITCH_ON_DISABLED = "switch_on_disabled"
READY = "ready_to_switch_on"
SWITCHED_ON = "switched_on"
OPERATION_ENABLED = "operation_enabled"
QUICK_STOP_ACTIVE = "quick_stop_active"
FAULT_REACTION = "fault_reaction_active"
FAULT = "fault"
UNKNOWN = "unknown"  # no statusword received yet

MODE_HOMING = 6
MODE_IP = 7
MODE_CSP = 8
# cycles after the homing start before the statusword's homing bits are believed: a drive that homed before
# may still show "attained" from then until it has taken the new start
HOMING_SETTLE_CYCLES = 4  # the start goes out in the 2nd cycle of the request


def decode_state(sw: int) -> str:
    """The CiA 402 state encoded in a statusword (masks of CiA 402 table 30)."""
    if sw & 0x4F == 0x00:
        return NOT_READY
    if sw & 0x4F == 0x40:
        return SWITCH_ON_DISABLED
    if sw & 0x6F == 0x21:
        return READY
    if sw & 0x6F == 0x23:
        return SWITCHED_ON
    if sw & 0x6F == 0x27:
        return OPERATION_ENABLED
    if sw & 0x6F == 0x07:
        return QUICK_STOP_ACTIVE
    if sw & 0x4F == 0x0F:
        return FAULT_REACTION
    if sw & 0x4F == 0x08:
        return FAULT
    return UNKNOWN


# every mask above is within 0x6F: the state is a function of sw & 0x6F (a table look-up in the cycle)
_STATE_OF = tuple(decode_state(v) for v in range(0x70))

ENABLE, DISABLE, QUICK_STOP, FAULT_RESET = "enable", "disable", "quick_stop", "fault_reset"
# enable, then start homing (controlword bit 4): the drive runs its homing method; the master only watches. The
# drive must be in homing mode (0x6060 = 6, set by SDO outside the cycle); any other request ends it
HOME = "home"


@dataclass
class Axis:
    """Master-side state of one drive: the request and the controlword it yields, one step per cycle."""

    mode: int = MODE_CSP
    request: str = DISABLE
    state: str = UNKNOWN
    _reset_phase: int = 0  # fault reset: 0 = bit 7 low, then 1 = bit 7 high (the rising edge)
    _after_reset: str = DISABLE  # what a pending fault reset leads to
    home_cycles: int = 0  # cycles since the homing start went out (0: not started)

    def ask(self, request: str) -> None:
        if request == ENABLE and self.request == FAULT_RESET and self.state in (FAULT, FAULT_REACTION):
            self._after_reset = ENABLE  # reset, then enable (an enable must not cancel the pending reset)
            return
        if request == HOME and self.request == HOME:
            return  # homing under way: not started again
        self.request = request
        self._reset_phase = 0
        self._after_reset = DISABLE
        self.home_cycles = 0

    def homing_status(self, statusword: int | None) -> str:
        """What a homing axis' statusword says: "homing", "homed" (attained and target reached) or "error";
        "" when the axis is not asked to home."""
        if self.request != HOME:
            return ""
        if self.home_cycles < HOMING_SETTLE_CYCLES or statusword is None:
            return "homing"
        if statusword & SW_HOMING_ERROR:
            return "error"
        if statusword & (SW_HOMING_ATTAINED | SW_TARGET_REACHED) == SW_HOMING_ATTAINED | SW_TARGET_REACHED:
            return "homed"
        return "homing"

    def update(self, statusword: int | None) -> int:
        """Decode ``statusword`` (None: none received yet) and return the next controlword."""
        if statusword is not None:
            self.state = _STATE_OF[statusword & 0x6F]
        s, r = self.state, self.request
        if s == OPERATION_ENABLED and r == ENABLE:  # the usual case, every cycle of a job
            return (CW_ENABLE_OPERATION | CW_IP_ENABLE) if self.mode == MODE_IP else CW_ENABLE_OPERATION
        if r == HOME and s == OPERATION_ENABLED:  # bit 4 low for one cycle, then high: the rising edge starts it
            self.home_cycles += 1
            return CW_ENABLE_OPERATION | (CW_HOMING_START if self.home_cycles > 1 else 0)
        if r == FAULT_RESET:
            if s not in (FAULT, FAULT_REACTION):
                self.request, self._after_reset = self._after_reset, DISABLE
                return CW_DISABLE_VOLTAGE
            if self._reset_phase == 0:
                self._reset_phase = 1
                return CW_DISABLE_VOLTAGE
            self._reset_phase = 0
            return CW_FAULT_RESET
        if s in (FAULT, FAULT_REACTION, UNKNOWN, NOT_READY):
            return CW_DISABLE_VOLTAGE
        if r == QUICK_STOP:
            if s in (OPERATION_ENABLED, QUICK_STOP_ACTIVE):
                return CW_QUICK_STOP
            self.request = DISABLE  # quick stop done (or never needed): the axis stays disabled
            return CW_DISABLE_VOLTAGE
        if r == DISABLE:
            return CW_DISABLE_VOLTAGE if s in (SWITCH_ON_DISABLED, READY, QUICK_STOP_ACTIVE) else CW_SHUTDOWN
        # r == ENABLE: one transition per cycle
        if s == SWITCH_ON_DISABLED:
            return CW_SHUTDOWN
        if s == READY:
            return CW_SWITCH_ON
        if s == QUICK_STOP_ACTIVE:
            return CW_DISABLE_VOLTAGE
        return self.enabled_word()

    def enabled_word(self) -> int:
        if self.request == HOME:  # homing starts on the next cycle's rising edge of bit 4
            return CW_ENABLE_OPERATION
        return CW_ENABLE_OPERATION | (CW_IP_ENABLE if self.mode == MODE_IP else 0)

    @property
    def enabled(self) -> bool:
        return self.state == OPERATION_ENABLED
