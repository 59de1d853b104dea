"""The service's ``home`` verb: CiA 402 homing (mode 6) of the joints cell.yaml gives a ``homing`` block, one at a
time in the cell's ``homing_order``, outside the control cycle.

The SDO part runs in a thread of its own (``ductpaint-home``), never in the cycle: per joint it writes the
homing method 0x6098, the speeds 0x6099:01/02, the acceleration 0x609A and the home offset 0x607C (the cell's SI
figures in the drive's counts) and the mode 0x6060 = 6, through ``Drivers.sdo_client`` (whose answers the cycle's
``read()`` hands over), then steps the job (``home`` with ``_step``: run, poll, failed, end). The job asks the
drive to home (controlword bit 4), watches its statusword, times the joint out and halts it on a stop. Once the
joint is homed, failed or stopped, the thread sets 0x6060 back to the mode the boot chose (CSP or IP).
"""

from __future__ import annotations

import threading
import time
from typing import Any

from ductpaint.cell import CellConfig
from ductpaint.drivers import DriveFault
from ductpaint.drivers import sdo as sdo_io
from ductpaint.drivers.cia402 import MODE_HOMING
from ductpaint.streamer.mailbox import CommandPort

POLL_S = 0.02  # how often the thread asks the job how the joint's homing goes
STEP_TIMEOUT_S = 5.0


def homing_objects(cell: CellConfig, name: str) -> list[tuple[int, int, str, int]]:
    """(index, sub, type, value) to write for a joint's homing, in the drive's counts, the mode last."""
    j = cell.joint(name)
    h = j.homing
    assert h is not None
    cpu = j.counts_per_unit
    return [(0x6098, 0, "i8", h.method),
            (0x6099, 1, "u32", round(h.speed_search * cpu)),
            (0x6099, 2, "u32", round(h.speed_zero * cpu)),
            (0x609A, 0, "u32", round(h.acceleration * cpu)),
            (0x607C, 0, "i32", round(j.sign * cpu * h.offset) + j.offset_counts),
            (0x6060, 0, "i8", MODE_HOMING)]


class Homer:
    """Runs ``cmd home`` for a service: :meth:`request` answers the operator at once; the thread does the rest."""

    def __init__(self, cell: CellConfig, drivers: Any, port: CommandPort) -> None:
        self.cell, self.drivers, self.port = cell, drivers, port
        self._thread: threading.Thread | None = None
        self.done = threading.Event()  # set when the last homing has ended (tests wait on it)
        self.done.set()

    def request(self, args: dict[str, Any]) -> tuple[bool, str | None, dict[str, Any]]:
        """(ok, error, extra) for the reply to ``home``: the job has begun homing (it checks the joint and its
        state, and names the joints in order), or why not."""
        r = self.port.submit("home", {"_step": "begin", "joint": args.get("joint")}, STEP_TIMEOUT_S)
        if not r.ok:
            return False, r.error, {}
        joints = (r.extra or {})["homing"]["joints"]
        self.done.clear()
        self._thread = threading.Thread(target=self._run, args=(joints,), name="ductpaint-home", daemon=True)
        self._thread.start()
        return True, None, {"homing": {"joints": joints}}

    def _run(self, joints: list[str]) -> None:
        failed: dict[str, str] = {}
        try:
            for name in joints:
                if not self._home_one(name, failed):
                    break
        finally:
            self.port.submit("home", {"_step": "end", "failed": failed}, STEP_TIMEOUT_S)
            self.done.set()

    def _write(self, name: str, objects: list[tuple[int, int, str, int]]) -> None:
        node = self.cell.joint(name).node_id
        for index, sub, typ, value in objects:
            with self.drivers.sdo_client(node) as client:
                sdo_io.write(client, sdo_io.Address(node, index, sub), sdo_io.encode(str(value), typ))

    def _home_one(self, name: str, failed: dict[str, str]) -> bool:
        try:
            self._write(name, homing_objects(self.cell, name))
        except DriveFault as exc:
            self._restore(name, failed)
            self.port.submit("home", {"_step": "failed", "joint": name, "reason": f"setting up homing: {exc}"},
                             STEP_TIMEOUT_S)
            return False
        r = self.port.submit("home", {"_step": "run", "joint": name}, STEP_TIMEOUT_S)
        status = "failed"
        while r.ok:  # until the job says homed or failed (a stop, a fault, the joint's timeout)
            r = self.port.submit("home", {"_step": "poll", "joint": name}, STEP_TIMEOUT_S)
            status = (r.extra or {}).get("homing", "failed") if r.ok else "failed"
            if status != "homing":
                break
            time.sleep(POLL_S)
        self._restore(name, failed)
        return status == "homed" and name not in failed

    def _restore(self, name: str, failed: dict[str, str]) -> None:
        """0x6060 back to the mode the boot chose; a drive left in homing mode cannot run a job: failed."""
        try:
            self._write(name, [(0x6060, 0, "i8", self.drivers.mode_of(name))])
        except DriveFault as exc:
            failed[name] = f"its mode of operation could not be set back after homing: {exc}"
