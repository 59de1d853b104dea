"""A simulated spray-gun I/O node (CiA 401 style): digital output 0x6200:01 bit 0 opens the gun, analog output
0x6411:01 sets the flux. The valve follows the output after the cell's valve on/off delays. It records every
command and every valve change with its time; when the master's heartbeat stops it drives its outputs to the
error values (0x6206/0x6207: gun closed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from ductpaint.cell import GunConfig
from ductpaint.drivers import gun as gunmap
from ductpaint.drivers.sim.node import SimNode


@dataclass(frozen=True)
class GunRecord:
    time_s: float  # when the output changed (the SYNC that applied it, or the error reaction)
    valve_s: float  # when the valve follows (time_s + the on or off delay)
    on: bool
    flux_l_min: float
    reason: str  # "command" | "master heartbeat lost" | "reset"


class SimGun(SimNode):
    def __init__(self, config: GunConfig, eds: Path, send, master_id: int = 0x7F,
                 stored_heartbeat_ms: int | None = None) -> None:
        self.config = config
        self.records: list[GunRecord] = []
        self.flux_log: list[tuple[float, float]] = []  # (time, flux L/min) at every change of the setpoint
        super().__init__(config.node_id, eds, send, "gun", master_id, stored_heartbeat_ms)
        self._reset_application()

    def _reset_application(self) -> None:
        was_on = getattr(self, "output_on", False)
        self.output_on = False
        self.flux_raw = 0
        if was_on:
            self._record(False, "reset")

    @property
    def flux_l_min(self) -> float:
        return gunmap.flux_from_raw(self.config, self.flux_raw)

    def valve_open(self, t: float) -> bool:
        """Whether the valve is open at time ``t`` (after the delays)."""
        state = False
        for r in self.records:
            if r.valve_s <= t:
                state = r.on
        return state

    def _record(self, on: bool, reason: str) -> None:
        delay = self.config.valve_on_delay_s if on else self.config.valve_off_delay_s
        self.records.append(GunRecord(self.now, self.now + delay, on, self.flux_l_min, reason))

    def write_live(self, index: int, sub: int, value) -> None:
        if index == 0x6200 and sub == 1:
            on = bool(value & gunmap.GUN_ON_BIT)
            if self.master_lost:
                on = False  # outputs stay at their error values until the master is back
            if on != self.output_on:
                self.output_on = on
                self._record(on, "command")
        elif index == 0x6411 and sub == 1 and int(value) != self.flux_raw:
            self.flux_raw = int(value)
            self.flux_log.append((self.now, self.flux_l_min))
            last = self.records[-1] if self.records else None
            if last is not None and last.time_s == self.now and last.reason == "command":
                self.records[-1] = replace(last, flux_l_min=self.flux_l_min)  # the same PDO switched the gun

    def on_master_lost(self) -> None:
        mode = self._value(0x6206, 1, 0xFF) if self.has(0x6206, 1) else 0xFF
        value = self._value(0x6207, 1, 0) if self.has(0x6207, 1) else 0
        if mode & gunmap.GUN_ON_BIT and not value & gunmap.GUN_ON_BIT and self.output_on:
            self.output_on = False
            self._record(False, "master heartbeat lost")
