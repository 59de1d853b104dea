"""The cyclic path: enable without a jump, stream a plan, gun on the same SYNC, disable, candump log."""

from __future__ import annotations

import dataclasses
import struct
import time

import can
import numpy as np
import pytest

from ductpaint.cell import load_cell
from ductpaint.drivers import DriveFault, bus_load
from ductpaint.plans.synthetic import synthetic_plan


def test_enable_holds_the_actual_position_then_disable(rig):
    before = [d.pos for d in rig.sim.drives]
    fb = rig.cycle()
    assert set(fb.axis_states) == {"unknown"}  # no TPDO before the first SYNC
    fb = rig.cycle()
    assert set(fb.axis_states) == {"switch_on_disabled"} and not fb.enabled and not fb.faulted
    assert np.allclose(
        fb.positions, [0.5 * (j.position_min + j.position_max) for j in rig.cell.joints], atol=1e-5
    )
    rig.drv.enable()
    # even a wrong setpoint while enabling is not sent: the target stays at the actual position
    seen = []
    for _ in range(6):
        fb = rig.cycle(positions=lambda t, fb: fb.positions if fb.enabled else fb.positions + 0.01)
        seen.append(fb.axis_states[0])
    assert seen[:4] == ["switch_on_disabled", "ready_to_switch_on", "switched_on", "operation_enabled"]
    assert fb.enabled
    assert [d.pos for d in rig.sim.drives] == pytest.approx(before, abs=1e-9)
    assert np.all(fb.following_error == 0.0)
    rig.drv.disable()
    fb = rig.until(lambda fb: set(fb.axis_states) == {"switch_on_disabled"}, 5)
    assert not fb.enabled and not fb.faulted
    assert [d.pos for d in rig.sim.drives] == pytest.approx(before, abs=1e-9)


def test_stream_a_synthetic_plan_and_read_the_feedback(rig, tmp_path):
    cell = rig.cell
    plan = synthetic_plan(cell, duration_s=12.0, rings=1)  # shorter ones exceed the v limits
    traj = plan.trajectory()
    rig.enable()
    k0 = rig.k
    worst = np.zeros(len(cell.joints))
    n = int(plan.duration_s / cell.period_s)
    for _ in range(n):
        fb = rig.cycle(positions=lambda t, fb: traj.sample(min(t - k0 * cell.period_s, plan.duration_s))[0])
        worst = np.maximum(worst, np.abs(fb.following_error))
        assert fb.enabled and not fb.faulted, rig.events
    windows = np.array([j.following_error_window for j in cell.joints])
    assert np.all(worst < 0.5 * windows)  # the drives follow within half their window
    assert np.any(worst > 1e-4)  # and they did move
    # the feedback is what the drives did, in SI
    for j, d, q in zip(cell.joints, rig.sim.drives, fb.positions, strict=True):
        assert q == pytest.approx(d.pos / j.counts_per_unit, abs=2 / j.counts_per_unit)
    end = traj.sample(plan.duration_s)[0]
    fb = rig.run(100, positions=end)
    assert fb.positions == pytest.approx(end, abs=1e-5)
    assert rig.events == []
    assert fb.counters["bad_frames"] == 0


def test_gun_switches_on_the_same_sync_as_the_motion(rig):
    rig.enable()
    rig.run(3)
    g = rig.sim.gun
    start = rig.fb.positions.copy()
    k_on = rig.k
    moved = start + np.r_[0.0001, np.zeros(9)]
    rig.cycle(positions=moved, gun_on=True, flux=0.17)
    t_on = (k_on) * rig.cell.period_s
    assert g.records[-1].on and g.records[-1].time_s == t_on
    assert g.records[-1].valve_s == pytest.approx(t_on + rig.cell.gun.valve_on_delay_s)
    assert g.records[-1].flux_l_min == pytest.approx(0.17, abs=1e-4)
    assert rig.sim.drives[0].demand == pytest.approx(moved[0] * 1e6)  # the same SYNC took the new target
    rig.run(10, positions=moved, gun_on=True, flux=0.17)
    assert not g.valve_open(t_on + 0.039) and g.valve_open(t_on + 0.041)
    k_off = rig.k
    rig.cycle(positions=moved, gun_on=False)
    assert not g.records[-1].on and g.records[-1].time_s == k_off * rig.cell.period_s
    assert [r.on for r in g.records] == [True, False]


def test_bad_setpoints_are_refused_and_nothing_is_sent(rig):
    rig.enable()
    fb = rig.cycle()
    sent = rig.drv.counters["frames_tx"]
    q = fb.positions.copy()
    bad = q.copy()
    bad[3] = np.nan
    with pytest.raises(DriveFault, match="joint j4 setpoint nan rad outside its limits"):
        rig.drv.write(bad, False, 0.0)
    bad = q.copy()
    j1 = rig.cell.joints[0]
    bad[0] = j1.position_max + 0.1
    with pytest.raises(
        DriveFault,
        match=rf"joint j1 setpoint {bad[0]} m outside its limits \[0, {j1.position_max:g}\]: nothing sent",
    ):
        rig.drv.write(bad, False, 0.0)
    with pytest.raises(DriveFault, match=r"\(9,\) positions for 10 joints"):
        rig.drv.write(q[:9], False, 0.0)
    with pytest.raises(DriveFault, match=r"gun node 11: flux 0\.5 L/min outside 0\.\.0\.3 L/min"):
        rig.drv.write(q, True, 0.5)
    with pytest.raises(DriveFault, match="no joint 'j11'"):
        rig.drv.quick_stop(["j11"])
    assert rig.drv.counters["frames_tx"] == sent
    positions = [d.pos for d in rig.sim.drives]
    rig.sim.step(rig.t)
    assert [d.pos for d in rig.sim.drives] == positions


def _drive_a_ramp(rig, cycles=60):
    rig.enable()
    start = rig.fb.positions.copy()
    step = np.linspace(0.0005, 0.005, len(start))
    rig.run(
        cycles,
        positions=lambda t, fb: start + step * min(1.0, (rig.k % cycles) / cycles),
        gun_on=True,
        flux=0.2,
    )
    rig.run(2, positions=start + step, gun_on=False)


def test_the_candump_log_reproduces_the_setpoints_sent(make_rig, tmp_path):
    log = tmp_path / "run.log"
    rig = make_rig(can_log=log)
    rig.boot()
    _drive_a_ramp(rig)
    rig.drv.close()  # flushes the log
    cell = rig.cell
    # decode with python-can's reader and our own unpacking, independent of the drivers' packing code
    frames = list(can.CanutilsLogReader(str(log)))
    tx = [m for m in frames if not m.is_rx]
    rx = [m for m in frames if m.is_rx]
    assert tx and rx
    assert any(m.arbitration_id == 0x601 for m in tx) and any(
        m.arbitration_id == 0x581 for m in rx
    )  # boot SDO
    syncs = [i for i, m in enumerate(tx) if m.arbitration_id == 0x080]
    assert len(syncs) == rig.k
    by_cycle = []
    last = -1
    for s in syncs:
        frames_of_cycle = {m.arbitration_id: m for m in tx[last + 1 : s]}
        last = s
        by_cycle.append(frames_of_cycle)
    compared = 0
    for k, q in rig.sent:
        cycle = by_cycle[k]
        enabled = rig.states[k]  # what the master knew when it wrote cycle k
        for i, j in enumerate(cell.joints):
            target, cw = struct.unpack("<iH", bytes(cycle[0x200 + j.node_id].data))
            if enabled[i] == "operation_enabled":  # the setpoint written is the one sent
                assert cw == 0x0F
                assert target == round(q[i] * j.counts_per_unit * j.sign) + j.offset_counts
                compared += 1
        gun = bytes(cycle[0x200 + cell.gun.node_id].data)
        assert len(gun) == 3
    assert compared >= 10 * 55
    gun_on = [bytes(c[0x20B].data)[0] & 1 for c in by_cycle]
    assert sum(gun_on) == 60
    flux = {struct.unpack("<h", bytes(c[0x20B].data[1:3]))[0]
            for c, on in zip(by_cycle, gun_on, strict=True) if on}
    assert flux == {round(0.2 / cell.gun.flux_max_l_min * 32767)}
    assert any(m.arbitration_id == 0x77F for m in tx)  # the master heartbeat is in the log too
    assert sum(1 for m in rx if m.arbitration_id == 0x181) >= rig.k - 1


def test_lock_step_runs_are_deterministic(cell, tmp_path, rig_cls, vcell):
    runs = []
    for n in range(2):
        log = tmp_path / f"run{n}.log"
        rig = rig_cls(vcell(cell), can_log=log)
        try:
            rig.boot()
            k_boot = rig.drv.counters["frames_tx"], rig.drv.counters["frames_rx"]
            _drive_a_ramp(rig)
            rig.drv.close()
        finally:
            rig.close()
        frames = list(can.CanutilsLogReader(str(log)))
        # the frames after the boot (where the simulator ran in real time), without the timestamps
        first_sync = next(i for i, m in enumerate(frames) if m.arbitration_id == 0x080)
        runs.append([(m.arbitration_id, bytes(m.data), m.is_rx) for m in frames[first_sync:]])
        assert k_boot[0] > 0
    assert runs[0] == runs[1]
    assert len(runs[0]) > 1000


def test_frame_sharing_puts_two_axes_in_one_rpdo(cell, make_rig, bus_kind, tmp_path, vcell):
    shared = vcell(cell, bus_kind, frame_sharing=True)
    log = tmp_path / "shared.log"
    rig = make_rig(shared, can_log=log)
    rig.boot()
    d2 = rig.sim.drive(2)
    assert [d2.value(0x1600, s) for s in range(3)] == [2, 0x00070020, 0x607A0020]
    assert d2.value(0x1400, 1) == 0x201  # j2 listens to j1's RPDO
    assert d2.value(0x1401, 1) == 0x302 and d2.value(0x1401, 2) == 0xFF  # its controlword, on change
    fb = rig.enable()
    start = fb.positions.copy()
    target = start + np.linspace(0.0005, 0.005, 10)
    fb = rig.run(60, positions=target)
    assert fb.positions == pytest.approx(target, abs=2e-5)
    assert not fb.faulted and rig.events == []
    rig.drv.close()
    tx = [m for m in can.CanutilsLogReader(str(log)) if not m.is_rx]
    syncs = [i for i, m in enumerate(tx) if m.arbitration_id == 0x080]
    steady = tx[syncs[-2] + 1 : syncs[-1]]
    ids = sorted(m.arbitration_id for m in steady)
    assert ids == [0x201, 0x203, 0x205, 0x207, 0x209, 0x20B]  # 5 shared RPDOs + the gun, no controlwords
    assert all(len(m.data) == 8 for m in steady if m.arbitration_id != 0x20B)
    load = bus_load(shared)
    assert load.frames_per_cycle == 5 + 10 + 1 + 1  # what the model counts is what went on the bus


def test_reference_cell_loads(cell):
    assert load_cell(cell.source).joints == cell.joints


def test_quick_stop_one_axis_while_moving(rig):
    fb = rig.enable()
    start = fb.positions.copy()
    ramp = np.zeros(10)
    ramp[0] = 0.2  # m, j1
    k0 = rig.k
    def q(t, fb):
        return start + ramp * min(1.0, (rig.k - k0) / 400)  # 0.125 m/s

    rig.run(40, positions=q)
    assert abs(rig.sim.drives[0].vel) > 100  # counts/s: it moves
    rig.drv.quick_stop(["j1"])
    seen = set()
    fb = rig.until(lambda fb: seen.add(fb.axis_states[0]) or fb.axis_states[0] == "switch_on_disabled", 50,
                   positions=q)
    assert "quick_stop_active" in seen
    assert abs(rig.sim.drives[0].vel) < 100
    assert all(s == "operation_enabled" for s in fb.axis_states[1:])
    assert not fb.faulted and rig.events == []


def test_real_time_mode_with_the_simulator_thread(cell, rig_cls, vcell):
    """The same master against the simulator's own thread on the monotonic clock (as ductpaint demo runs)."""
    # a loaded machine stalls threads for tens of ms: a generous consumer timeout keeps this about function
    slack = dataclasses.replace(cell, heartbeat=dataclasses.replace(cell.heartbeat, consumer_timeout_s=5.0))
    rig = rig_cls(vcell(slack))
    try:
        rig.sim.start()
        rig.drv.boot()
        rig.drv.enable()
        period = rig.cell.period_s
        t0 = time.monotonic()
        fb = None
        for k in range(150):
            while time.monotonic() < t0 + k * period:
                time.sleep(0.0005)
            now = time.monotonic()
            fb = rig.drv.read(now)
            rig.drv.write(fb.positions, False, 0.0)
            rig.drv.sync(now)
        assert fb.enabled and not fb.faulted, rig.drv.counters
        assert all(not d.master_lost and d.state == "operation_enabled" for d in rig.sim.drives)
    finally:
        rig.close()


def test_a_can_log_that_cannot_be_written_is_refused(cell, vcell, tmp_path):
    from ductpaint.drivers import Drivers, open_bus

    c = vcell(cell)
    bus = open_bus(c.bus)
    try:
        with pytest.raises(DriveFault, match=r"cannot write the CAN log .*/nowhere/run.log: No such file"):
            Drivers(c, bus, can_log=tmp_path / "nowhere" / "run.log")
    finally:
        bus.shutdown()


def test_the_drive_holds_its_software_limit(rig):
    """A drive whose own 0x607D is tighter than the cell's limits stops there and says so (statusword bit 11)."""
    fb = rig.enable()
    d = rig.sim.drive(1)
    limit = round(d.pos) + 1000  # 1 mm above the start
    d.local.set_data(0x607D, 2, limit.to_bytes(4, "little", signed=True))
    d.settings_changed()
    start = fb.positions.copy()
    k0 = rig.k
    fb = rig.run(150, positions=lambda t, fb: start + np.r_[0.002 * min(1.0, (rig.k - k0) / 100), np.zeros(9)])
    assert d.pos == pytest.approx(limit, abs=2)
    assert fb.positions[0] == pytest.approx(start[0] + 0.001, abs=2e-6)
    sw = d.statusword
    assert sw & 0x0800 and fb.axis_states[0] == "operation_enabled"
