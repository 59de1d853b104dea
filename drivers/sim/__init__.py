"""Simulated CiA 402 drives and a spray-gun node that speak the same frames as the real ones.

``SimCell(cell, channel)`` puts one node per joint (built from the joint's device file) and the gun node on a
python-can bus; ``step(now_s)`` for lock-step runs, ``start()``/``stop()`` for real time. Fault injection:
``silence``, ``inject_emcy``, ``fault``, ``freeze``, ``reboot``, ``refuse``, ``short_pdo``, ``send_raw``.
"""

from ductpaint.drivers.sim.cell import SimCell
from ductpaint.drivers.sim.drive import SimDrive
from ductpaint.drivers.sim.gun import GunRecord, SimGun

__all__ = ["GunRecord", "SimCell", "SimDrive", "SimGun"]
