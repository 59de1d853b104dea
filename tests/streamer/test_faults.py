"""Each fault while painting: the gun closes at once, the healthy axes stop along the path, the lost axis is
quick-stopped, and the job stays in fault until reset. Driven through Zenoh against the simulated cell."""

from __future__ import annotations

import can


def _painting(live, short_plan) -> None:
    folder, _ = short_plan
    c = live.client
    assert c.cmd("load", {"plan": str(folder)})["ok"]
    assert c.cmd("enable")["ok"]
    c.wait_entered("ready", 0, 20)
    mark = c.mark()
    assert c.cmd("start")["ok"]
    c.wait_event(lambda e: e["kind"] == "gun" and e["on"], 60, "painting (the gun open)", mark)


def _fault_checks(live, source: str | tuple[str, ...], joint: str | None) -> dict:
    c = live.client
    sources = (source,) if isinstance(source, str) else source
    c.wait_entered("fault", 0, 20)
    s = c.wait(lambda s: s["state"] == "fault" and s["rate"] == 0.0, 20, "at rest along the path")
    with c._lock:
        ev = [e for e in c.events if e["kind"] == "fault"]
    assert ev and ev[0]["source"] in sources, ev
    if joint is not None:
        assert ev[0]["joint"] == joint
    t_fault = ev[0]["t"]
    gun_off = [e for e in c.events if e["kind"] == "gun" and not e["on"] and e["t"] >= t_fault]
    assert gun_off and gun_off[0]["t"] == t_fault  # in the same cycle as the fault
    # refused while in fault; nothing changes
    r = c.cmd("start")
    assert not r["ok"] and r["state"] == "fault"
    r = c.cmd("resume")
    assert not r["ok"] and r["state"] == "fault"
    return s


def _on_path_after(live) -> None:
    """Every setpoint from the fault on is on the plan's path (the job's own record of what it sent)."""
    job = live.job
    traj = job.prepared.traj
    q = traj.position(job.ts.state.s)
    assert max(abs(q - job.q_cmd)) < 1e-12


def _others_enabled(live, lost: int) -> None:
    """The lost axis left operation enabled (quick stop); the healthy ones still follow the path."""
    from ductpaint.drivers import cia402

    sim = live.rig.sim
    for j in live.rig.cell.joints:
        state = sim.drive(j.node_id).state
        if j.node_id == lost:
            assert state != cia402.OPERATION_ENABLED, (j.name, state)
        else:
            assert state == cia402.OPERATION_ENABLED, (j.name, state)


def test_heartbeat_loss_quick_stops_that_axis(live, short_plan):
    _painting(live, short_plan)
    live.rig.sim.silence(5)
    # a silent node's feedback stops first: its following error or its heartbeat, whichever comes first
    _fault_checks(live, ("heartbeat_lost", "following_error", "feedback_missing"), "j5")
    live.client.wait(lambda s: any(f["source"] == "heartbeat_lost" for f in s["faults"]), 20, "heartbeat lost")
    _on_path_after(live)
    _others_enabled(live, 5)
    live.rig.sim.silence(5, False)


def test_emcy_then_reset_and_retract(live, short_plan):
    _painting(live, short_plan)
    live.rig.sim.inject_emcy(4, 0x2310)
    _fault_checks(live, "emcy", "j4")
    _on_path_after(live)
    _others_enabled(live, 4)
    c = live.client
    r = c.cmd("reset")
    assert r["ok"], r
    s = c.wait(lambda s: s["state"] == "stopped", 30, "stopped after the reset")
    assert not s["faults"]
    assert c.cmd("retract")["ok"]
    c.wait(lambda s: s["state"] == "done", 60, "retracted")


def test_following_error(live, short_plan):
    _painting(live, short_plan)
    live.rig.sim.freeze(2)  # encoder stuck: the drive moves on, the feedback does not
    _fault_checks(live, "following_error", "j2")
    _on_path_after(live)
    _others_enabled(live, 2)


def test_drive_fault(live, short_plan):
    _painting(live, short_plan)
    live.rig.sim.fault(7)
    s = live.client.wait(lambda s: s["state"] == "fault", 20, "fault")
    assert any(f.get("joint") == "j7" for f in s["faults"])
    live.client.wait(lambda s: s["rate"] == 0.0 and not s["gun"]["on"], 20, "at rest, gun closed")


def test_bus_error(live, short_plan):
    _painting(live, short_plan)
    with live.rig.sim._lock:
        live.rig.sim.bus.send(can.Message(arbitration_id=0x20000004, is_error_frame=True, is_extended_id=True,
                                          data=bytes(8)))
    _fault_checks(live, "bus_error", None)


def test_overrun_streak_is_a_fault(cell, short_plan, tmp_path):
    """A cycle that cannot keep its deadlines (here: 6 ms of extra work in a 4 ms cycle) faults the job."""
    import time

    from ductpaint.service.runner import Streamer
    from ductpaint.service.script import ScriptFeed
    from ductpaint.service.sim_rig import boot_sim
    from ductpaint.streamer.prepared import prepare_plan

    _, plan = short_plan
    rig = boot_sim(cell, realtime=True)
    try:
        feed = ScriptFeed([], prepare_plan(plan, rig.cell))
        slow = {"on": False}

        def script(job, t):
            if job.state == "running" and job.ts.state.s > 0.5:
                slow["on"] = True
            if slow["on"]:
                time.sleep(0.006)
            return feed(job, t)

        st = Streamer(rig.cell, rig.drivers, realtime=True, zenoh=False, script=script, overrun_limit=5)
        st.run(lambda job: job.state == "fault" and job.ts.at_rest, max_job_s=30.0)
        summary = st.close()
    finally:
        rig.close()
    assert summary["state"] == "fault"
    assert summary["faults"][0]["source"] == "cycle" and "overrun" in summary["faults"][0]["text"]
    assert summary["cycle"]["worst_overrun_streak"] >= 5


def _gun_node_fault(live, short_plan, inject, sources) -> None:
    _painting(live, short_plan)
    gun = live.rig.cell.gun.node_id
    inject(gun)
    _fault_checks(live, sources, "gun")  # the gun closes in the fault's cycle
    s = live.client.wait(lambda s: s["rate"] == 0.0 and not s["gun"]["on"], 20, "at rest, gun closed")
    _on_path_after(live)  # the axes stopped along the path ...
    _others_enabled(live, lost=-1)  # ... every one of them still enabled: none was quick-stopped
    faults = s["faults"]
    assert all("bus error" not in f["text"] for f in faults), faults
    assert all(f["source"] != "bus" for f in faults), faults
    assert not [e for e in live.client.events if e["kind"] == "fault" and "bus error" in e["text"]]
    assert not live.rig.sim.gun.valve_open(live.rig.sim.gun.records[-1].valve_s + 1.0)


def test_gun_node_heartbeat_loss_closes_the_gun_and_stops_along_the_path(live, short_plan):
    _gun_node_fault(live, short_plan, live.rig.sim.silence, ("heartbeat_lost", "feedback_missing"))
    live.rig.sim.silence(live.rig.cell.gun.node_id, False)


def test_gun_node_emcy_closes_the_gun_and_stops_along_the_path(live, short_plan):
    _gun_node_fault(live, short_plan, lambda node: live.rig.sim.inject_emcy(node, 0x5000), "emcy")


def test_a_failing_drive_request_still_syncs_and_faults_the_job(cell, short_plan):
    """A request the drivers refuse (here: enable) is a fault of the job naming it; the cycle's write and SYNC
    still go out, in that cycle too, so the drives never lose the master's SYNC and heartbeat."""
    from ductpaint.drivers import DriveFault
    from ductpaint.service.runner import Streamer
    from ductpaint.service.script import ScriptFeed
    from ductpaint.service.sim_rig import boot_sim
    from ductpaint.streamer.prepared import prepare_plan

    class RefusingEnable:
        """The real drivers, except that enable() raises."""

        def __init__(self, drivers) -> None:
            self._drivers = drivers

        def __getattr__(self, name):
            return getattr(self._drivers, name)

        def enable(self, joints=None) -> None:
            raise DriveFault("enable refused (injected)")

    _, plan = short_plan
    rig = boot_sim(cell)
    try:
        feed = ScriptFeed([], prepare_plan(plan, rig.cell))
        st = Streamer(rig.cell, RefusingEnable(rig.drivers), sim=rig.sim, zenoh=False, script=feed)
        syncs = [d._sync_count for d in rig.sim.drives]
        st.run(lambda job: job.state == "fault" and st.cycle.k > 50, max_job_s=2.0)
        cycles = st.cycle.k
        summary = st.close()
        syncs = [d._sync_count - s for d, s in zip(rig.sim.drives, syncs, strict=True)]
    finally:
        rig.close()
    assert summary["state"] == "fault"
    text = summary["faults"][0]["text"]
    assert "enable request failed" in text and "injected" in text, text
    assert syncs == [cycles] * len(syncs)  # one SYNC per cycle, the failing cycle's included


def test_drive_fault_reset_of_that_axis_alone(live, short_plan):
    _painting(live, short_plan)
    sim = live.rig.sim
    sim.fault(7)  # over-current on j7
    c = live.client
    _fault_checks(live, ("fault", "emcy"), "j7")
    _others_enabled(live, 7)
    before = {j.node_id: sim.drive(j.node_id).pos for j in live.rig.cell.joints}
    r = c.cmd("reset", {"joint": "j1"})  # a joint without a fault: its faults cleared (none), j7's remain
    assert r["ok"] and r["state"] == "fault"
    r = c.cmd("reset", {"joint": "nope"})
    assert not r["ok"] and "reset: no joint 'nope'" in r["error"]
    r = c.cmd("reset", {"joint": "j7"})
    assert r["ok"], r
    s = c.wait(lambda s: s["state"] == "stopped", 30, "stopped after the reset of j7")
    assert not s["faults"]
    assert sim.drive(7).state == "operation_enabled" and sim.drive(7).error_code == 0
    # nothing jumped: every axis within a few counts of where it stood at rest, except j7 when its quick stop
    # left it off the path: then the job moves it back on (a "rejoin", a jerk-limited free move, no limit event)
    rejoined = any(e["kind"] == "rejoin" for e in c.events)
    for nid, p in before.items():
        if nid == 7 and rejoined:
            continue
        assert abs(sim.drive(nid).pos - p) < 50, nid
    assert not [e for e in c.events if e["kind"] == "limit"]
    assert all(sim.drive(j.node_id).state == "operation_enabled" for j in live.rig.cell.joints)
    assert all(e.get("joint") == "j7" for e in c.events if e["kind"] == "fault")  # no fault came back
    assert c.cmd("retract")["ok"]
    c.wait(lambda s: s["state"] == "done", 60, "retracted")
