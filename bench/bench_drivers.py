"""Driver work per cycle and bus load, against canopen's PDO objects measured in the same run.

    python bench/bench_drivers.py [--cycles N] [--json]

One cycle of driver work: take in 10 TPDOs (position + statusword) and decode them to SI, pack and send 10
RPDOs (target + controlword) and the gun RPDO, send the SYNC and the master heartbeat when due. Ours is
``Drivers.read`` + ``write`` + ``sync`` (struct packing, frames read from the bus directly); the baseline does
the same through canopen's PDO maps (``Map.on_message`` decoding, ``Variable.raw``, ``Map.transmit``) and
canopen's SYNC producer. Both run on python-can's virtual bus, cycle by cycle interleaved, with the TPDOs put
on the bus before each timed cycle. Prints p50/p99/max per cycle and the ratio of the medians, then the bus
load of the reference cell at 1 Mbit/s for 4 ms and 2 ms cycles with and without frame sharing.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import struct
import sys
import time
import uuid
from collections import deque
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402
import canopen  # noqa: E402

from ductpaint.cell import load_cell  # noqa: E402
from ductpaint.drivers import Drivers, bus_load, open_bus  # noqa: E402
from ductpaint.drivers.bus import virtual_bus  # noqa: E402
from ductpaint.drivers.busload import DRIVE_EDS, GUN_EDS  # noqa: E402
from ductpaint.drivers.sim import SimCell  # noqa: E402


class _NullBus(can.BusABC):
    """A bus that costs nothing: ``send`` drops the frame, ``recv`` returns what ``feed`` queued. With it the
    figures are the drivers' own work, without python-can's virtual-bus copies."""

    def __init__(self) -> None:
        super().__init__(channel="null")
        self.rx: deque[can.Message] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout):
        return (self.rx.popleft() if self.rx else None), False


def _percentiles(xs: list[float]) -> dict:
    a = np.array(xs) * 1e6
    return {
        "p50_us": float(np.percentile(a, 50)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def _canopen_nodes(cell, network):
    """RemoteNodes whose PDO maps are set locally to the layout the drivers configure."""
    nodes = []
    for j in cell.joints:
        node = canopen.RemoteNode(j.node_id, canopen.import_od(str(DRIVE_EDS), j.node_id))
        network.add_node(node)
        rp, tp = node.rpdo[1], node.tpdo[1]
        rp.clear()
        rp.add_variable(0x607A)
        rp.add_variable(0x6040)
        rp.cob_id, rp.enabled, rp.trans_type = 0x200 + j.node_id, True, 1
        tp.clear()
        tp.add_variable(0x6064)
        tp.add_variable(0x6041)
        tp.cob_id, tp.enabled, tp.trans_type = 0x180 + j.node_id, True, 1
        network.subscribe(tp.cob_id, tp.on_message)
        nodes.append(node)
    gun = canopen.RemoteNode(cell.gun.node_id, canopen.import_od(str(GUN_EDS), cell.gun.node_id))
    network.add_node(gun)
    gp = gun.rpdo[1]
    gp.clear()
    gp.add_variable(0x6200, 1)
    gp.add_variable(0x6411, 1)
    gp.cob_id, gp.enabled, gp.trans_type = 0x200 + cell.gun.node_id, True, 1
    return nodes, gp


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    base = load_cell(ROOT / "config" / "cell.yaml")
    cell = dataclasses.replace(
        base, bus=dataclasses.replace(base.bus, interface="virtual", channel=f"bench-{uuid.uuid4().hex[:8]}")
    )
    n = len(cell.joints)
    period = cell.period_s

    # ours: a booted master (boot against the simulator, then the simulator leaves the bus)
    sim = SimCell(cell)
    sim.start()
    bus = open_bus(cell.bus)
    drv = Drivers(cell, bus)
    drv.boot()
    sim.close()
    # the baseline: canopen's PDO objects on a bus of their own (neither path copies frames for the other)
    channel2 = cell.bus.channel + "-canopen"
    bus2 = virtual_bus(channel2)  # the same virtual-bus implementation as ours (open_bus)
    network = canopen.Network(bus2)
    nodes, gun_pdo = _canopen_nodes(cell, network)
    # the nodes' side of each bus: puts the TPDOs on it and takes (and drops) what the master sends
    peer = virtual_bus(cell.bus.channel)
    peer2 = virtual_bus(channel2)
    tpdos = [
        can.Message(
            arbitration_id=0x180 + j.node_id,
            is_extended_id=False,
            data=struct.pack(
                "<iH", round(0.5 * (j.position_min + j.position_max) * j.counts_per_unit), 0x1237
            ),
        )
        for j in cell.joints
    ]
    heartbeats = [
        can.Message(arbitration_id=0x700 + nid, data=b"\x05", is_extended_id=False)
        for nid in [j.node_id for j in cell.joints] + [cell.gun.node_id]
    ]
    gains = np.array([j.sign * j.counts_per_unit for j in cell.joints])
    offsets = np.array([j.offset_counts for j in cell.joints], dtype=float)
    hb_every = round(cell.heartbeat.master_period_s / period)
    drv.enable()

    def feed(k: int) -> None:
        for p in (peer, peer2):
            for m in tpdos:
                p.send(m)
            if k % hb_every == 0:
                for m in heartbeats:
                    p.send(m)

    def drain() -> None:
        for p in (peer, peer2):
            while p.recv(0.0) is not None:
                pass

    def ours(k: int) -> float:
        t = k * period
        t0 = time.perf_counter()
        fb = drv.read(t)
        drv.write(fb.positions, True, 0.17)
        drv.sync(t)
        return time.perf_counter() - t0

    rp_vars = [(node.rpdo[1]["Target position"], node.rpdo[1]["Controlword"], node.rpdo[1]) for node in nodes]
    tp_vars = [(node.tpdo[1]["Position actual value"], node.tpdo[1]["Statusword"]) for node in nodes]
    g_do, g_ao = gun_pdo[0], gun_pdo[1]

    def baseline(k: int) -> float:
        t0 = time.perf_counter()
        while (msg := network.bus.recv(0.0)) is not None:
            network.notify(msg.arbitration_id, msg.data, msg.timestamp)
        counts = np.array([pos.raw for pos, _ in tp_vars], dtype=float)
        sws = [sw.raw for _, sw in tp_vars]
        q = (counts - offsets) / gains
        target = np.rint(q * gains + offsets).astype(int)
        for i, (tv, cw, pdo) in enumerate(rp_vars):
            tv.raw = int(target[i])
            cw.raw = 0x0F if sws[i] & 0x6F == 0x27 else 0x06
            pdo.transmit()
        g_do.raw = 1
        g_ao.raw = round(0.17 / cell.gun.flux_max_l_min * 32767)
        gun_pdo.transmit()
        network.sync.transmit()
        if k % hb_every == 0:
            network.send_message(0x77F, b"\x05")
        return time.perf_counter() - t0

    def measure(cycles: int, feed, drain) -> tuple[dict, dict]:
        for k in range(50):  # warm up (and let the axes reach operation enabled in the master's view)
            feed(k)
            ours(k)
            while network.bus.recv(0.0) is not None:
                pass
            drain()
        gc.collect()
        gc.disable()
        t_ours, t_base = [], []
        try:
            for k in range(50, 50 + cycles):
                feed(k)
                t_ours.append(ours(k))
                t_base.append(baseline(k))
                drain()
        finally:
            gc.enable()
        return _percentiles(t_ours), _percentiles(t_base)

    ours_p, base_p = measure(args.cycles, feed, drain)
    # the same work without the transport: both paths on a bus that costs nothing
    null, null2 = _NullBus(), _NullBus()
    drv.bus, network.bus = null, null2

    def feed_null(k: int) -> None:
        for b in (null, null2):
            b.rx.extend(tpdos)
            if k % hb_every == 0:
                b.rx.extend(heartbeats)

    ours_null, base_null = measure(args.cycles, feed_null, lambda: None)
    loads = {}
    for sharing in (False, True):
        for p in (0.004, 0.002):
            b = bus_load(base, sharing=sharing, period_s=p, bitrate=1_000_000)
            loads[f"{p * 1e3:g}ms{'_shared' if sharing else ''}"] = {
                "period_ms": p * 1e3,
                "frame_sharing": sharing,
                "bits_per_cycle": b.bits_per_cycle,
                "frames_per_cycle": b.frames_per_cycle,
                "load": round(b.load, 4),
                "within_budget": b.ok,
            }
    out = {
        "cycles": args.cycles,
        "work": f"{n} TPDOs in, {n} RPDOs + gun RPDO + SYNC + heartbeat out",
        "drivers": ours_p,
        "canopen_pdo": base_p,
        "ratio_p50": base_p["p50_us"] / ours_p["p50_us"],
        "ratio_p99": base_p["p99_us"] / ours_p["p99_us"],
        "null_bus": {
            "drivers": ours_null,
            "canopen_pdo": base_null,
            "ratio_p50": base_null["p50_us"] / ours_null["p50_us"],
            "ratio_p99": base_null["p99_us"] / ours_null["p99_us"],
        },
        "bus_load_1mbit": loads,
        "budget": base.bus.load_budget,
    }
    for b in (bus, bus2, peer, peer2, null, null2):
        b.shutdown()
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"driver work per cycle ({out['work']}), {args.cycles} cycles, interleaved:")
    for title, (o, b) in (
        ("on python-can's virtual bus", (ours_p, base_p)),
        ("driver code only (a bus that costs nothing)", (ours_null, base_null)),
    ):
        print(f" {title}:")
        for name, p in (("drivers (struct)", o), ("canopen PDO objects", b)):
            print(f"  {name:22s} p50 {p['p50_us']:7.1f} us   p99 {p['p99_us']:7.1f} us   "
                  f"max {p['max_us']:8.1f} us")
        print(f"  canopen / drivers: {b['p50_us'] / o['p50_us']:.2f}x at p50, "
              f"{b['p99_us'] / o['p99_us']:.2f}x at p99")
    print(f"bus load at 1 Mbit/s (worst-case bits with stuffing; budget {base.bus.load_budget:.0%}):")
    for v in loads.values():
        print(
            f"  {v['period_ms']:g} ms {'shared ' if v['frame_sharing'] else 'plain  '} "
            f"{v['bits_per_cycle']:5d} bits  {v['frames_per_cycle']:2d} frames  {v['load']:6.1%}  "
            f"{'ok' if v['within_budget'] else 'over budget'}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
