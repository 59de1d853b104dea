"""Run the simulated cell in real time on a bus, for tools and a master in another process:

    python -m ductpaint.drivers.sim --cell config/cell.yaml --interface socketcan --channel vcan0 [--seconds 60]

The nodes answer boot, SDO, SYNC and heartbeats as the cell's drives and gun node would; ``candump vcan0``
shows the traffic. Stops after ``--seconds`` (default: until Ctrl-C) and prints what the gun did.
"""

from __future__ import annotations

import argparse
import sys
import time

from ductpaint.cell import ConfigError, load_cell
from ductpaint.drivers.errors import DriveFault
from ductpaint.drivers.sim.cell import SimCell


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ductpaint.drivers.sim", description=__doc__.splitlines()[0])
    ap.add_argument("--cell", required=True, help="cell configuration (YAML)")
    ap.add_argument("--interface", help="python-can interface (default: the cell's)")
    ap.add_argument("--channel", help="channel (default: the cell's)")
    ap.add_argument("--seconds", type=float, default=None, help="stop after this long")
    args = ap.parse_args(argv)
    try:
        cell = load_cell(args.cell)
        sim = SimCell(cell, channel=args.channel or cell.bus.channel,
                      interface=args.interface or cell.bus.interface)
    except (ConfigError, DriveFault, OSError, ValueError) as exc:
        print(f"ductpaint.drivers.sim: {exc}", file=sys.stderr)
        return 2
    end = None if args.seconds is None else time.monotonic() + args.seconds
    print(f"simulating {len(sim.drives)} drives and gun node {cell.gun.node_id} on "
          f"{args.interface or cell.bus.interface}/{args.channel or cell.bus.channel}", flush=True)
    sim.start()
    try:
        while end is None or time.monotonic() < end:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        sim.close()
    for r in sim.gun.records:
        print(f"gun {'on ' if r.on else 'off'} at {r.time_s:.3f} s (valve {r.valve_s:.3f} s), "
              f"{r.flux_l_min:.3f} L/min: {r.reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
