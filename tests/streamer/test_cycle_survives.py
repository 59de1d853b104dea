"""A cycle that survives its own job: an exception in any stage (read, update, requests, write, sync, hand-over,
simulator step) never ends the loop. Each case paints in lock-step, injects the exception once (the update
also for good), and decodes the frames another node took off the bus (python-can + struct, no streamer code):
a SYNC every cycle, the master heartbeat on its grid, the gun closed within one cycle, no setpoint jump."""

from __future__ import annotations

import can
import numpy as np
import pytest

from ductpaint.service.runner import Streamer
from ductpaint.service.runrecord import RunRecord
from ductpaint.service.script import ScriptFeed
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.cycle import snapshot_dict
from ductpaint.streamer.prepared import prepare_plan
from tests.streamer.conftest import decode_log, quantum

HB_ID = 0x77F


class Injected(Exception):
    """The exception every case injects."""


class Faulty:
    """The real drivers (or simulator), except that the method named ``name`` raises while ``armed``; ``after``
    runs the real method first (a sync that sent its frames, then failed)."""

    def __init__(self, inner, name: str, after: bool = False) -> None:
        self._inner, self._name, self._after = inner, name, after
        self.armed = 0  # how many calls still raise

    def __getattr__(self, attr):
        real = getattr(self._inner, attr)
        if attr != self._name:
            return real

        def call(*a, **kw):
            if self.armed:
                self.armed -= 1
                if self._after:
                    real(*a, **kw)
                raise Injected(f"{attr} failed (injected)")
            return real(*a, **kw)

        return call


def painting(job) -> bool:
    return job.state == "running" and job._gun_on and job.ts.state.s > 1.5


def run_with(cell, plan, tmp_path, arm, stage: str, extra_cycles: int = 150, wrap=None, until=None):
    """Paint until the gun is on, then ``arm(ctx)`` once; cycle on for ``extra_cycles``. Returns (summary,
    decoded frames, the streamer, the cycle the exception was armed in)."""
    record = RunRecord(tmp_path / "runs", plan.name, {"plan": plan.name})
    rig = boot_sim(cell, can_log=record.can_log)
    tap = can.Bus(interface="virtual", channel=rig.cell.bus.channel)
    tapped: list[can.Message] = []
    ctx: dict = {"rig": rig}
    try:
        drivers = Faulty(rig.drivers, stage, after=stage == "sync") if stage in ("read", "write", "sync", "enable") \
            else rig.drivers
        sim = Faulty(rig.sim, "step") if stage == "step" else rig.sim
        ctx["drivers"], ctx["sim"] = drivers, sim
        feed = ScriptFeed([], prepare_plan(plan, rig.cell))

        def script(job, t):
            while (msg := tap.recv(0.0)) is not None:
                tapped.append(msg)
            if "k" not in ctx and (painting(job) or stage == "enable"):
                ctx["k"] = st.cycle.k
                arm(ctx)
            return feed(job, t)

        st = Streamer(rig.cell, drivers, sim=sim, zenoh=False, record=record, script=script)
        ctx["st"] = st
        if wrap is not None:
            wrap(ctx)
        st.run(lambda job: "k" in ctx and st.cycle.k >= ctx["k"] + extra_cycles and (until is None or until()),
               max_job_s=60.0)
        ctx["state"] = snapshot_dict(st.mailbox.take(0)[0])
        summary = st.close()
        while (msg := tap.recv(0.0)) is not None:
            tapped.append(msg)
    finally:
        tap.shutdown()
        rig.close()
    log = tmp_path / "tap.log"
    with can.CanutilsLogWriter(str(log)) as w:
        for m in tapped:
            w.on_message_received(m)
    return summary, decode_log(log, rig.cell), st, ctx


def check_frames(cell, dec, st, k_fault: int) -> None:
    """SYNC every cycle, heartbeat on its grid, gun closed within a cycle of the fault, no setpoint jump."""
    syncs = [i for i, (cid, _) in enumerate(dec.frames) if cid == 0x080]
    assert len(syncs) == st.cycle.k  # one SYNC per cycle, the failing ones included
    per_hb = round(cell.heartbeat.master_period_s / cell.period_s)
    sync_no = np.cumsum([cid == 0x080 for cid, _ in dec.frames])
    hb_at = [int(sync_no[i]) for i, (cid, _) in enumerate(dec.frames) if cid == HB_ID]
    assert hb_at[0] == 1 and np.diff(hb_at).tolist() == [per_hb] * (len(hb_at) - 1), np.unique(np.diff(hb_at))
    assert dec.gun_on[k_fault - 5:k_fault].any()  # it was painting
    assert not dec.gun_on[k_fault + 1:].any()  # closed in the fault's cycle or the next, and stays closed
    dt = cell.period_s
    vmax = np.array([j.velocity_max for j in cell.joints])
    step = np.abs(np.diff(dec.q, axis=0))  # from the first SYNC: the targets before enable are the actual ones
    assert (step <= vmax * dt * 1.01 + 2 * quantum(cell)).all(), (step / (vmax * dt)).max(axis=0)


def _fault_event(st, stage: str) -> dict:
    evs = [e for e in st.io.events if e["kind"] == "fault" and e.get("exception", {}).get("stage") == stage]
    assert evs, [e for e in st.io.events if e["kind"] == "fault"]
    ex = evs[0]["exception"]
    assert ex["type"] == "Injected" and "injected" in ex["message"], ex
    return ex


@pytest.mark.parametrize("stage", ["read", "write", "sync", "step", "enable"])
def test_a_stage_that_raises_once_is_a_fault_and_the_cycle_goes_on(cell, short_plan, tmp_path, stage):
    """read / write / sync (after its frames) / the simulator's step / a request (enable): one exception, the
    loop goes on, the job faults naming it and stops along the path, gun closed."""
    _, plan = short_plan

    def arm(ctx):
        (ctx["sim"] if stage == "step" else ctx["drivers"]).armed = 1

    summary, dec, st, ctx = run_with(cell, plan, tmp_path, arm, stage)
    ex = _fault_event(st, {"step": "simulator step", "enable": "enable request"}.get(stage, stage))
    assert ex["where"].startswith("streamer/test_cycle_survives.py:") or "test_cycle_survives" in ex["where"], ex
    assert summary["state"] == "fault"
    texts = " ".join(f["text"] for f in summary["faults"])
    assert "Injected" in texts and "injected" in texts, summary["faults"]
    if stage != "enable":
        check_frames(cell, dec, st, ctx["k"])


def test_a_hand_over_that_raises_once_is_a_fault_and_the_cycle_goes_on(cell, short_plan, tmp_path):
    _, plan = short_plan

    def arm(ctx):
        mailbox = ctx["st"].mailbox
        real = mailbox.put

        def put(value):  # the snapshot goes out every few cycles: the fault is in the cycle that puts one
            mailbox.put = real
            ctx["k"] = ctx["st"].cycle.k
            raise Injected("mailbox put failed (injected)")

        mailbox.put = put

    summary, dec, st, ctx = run_with(cell, plan, tmp_path, arm, "hand-over")
    _fault_event(st, "hand-over")
    assert summary["state"] == "fault" and "hand-over raised Injected" in summary["faults"][0]["text"]
    check_frames(cell, dec, st, ctx["k"])


def _failing_update(ctx, times: int) -> None:
    job = ctx["st"].job
    real = job.update
    left = {"n": times}

    def update(inp):
        out = real(inp)  # the job's own work done (its path advanced), then the failure
        if left["n"]:
            left["n"] -= 1
            raise Injected("update failed (injected)")
        return out

    job.update = update


def test_an_update_that_raises_once_holds_then_stops_along_the_path(cell, short_plan, tmp_path):
    """The cycle holds the last setpoints with the gun closed for that cycle, replies, SYNCs; the next update
    takes the fault (naming the exception) and the job stops along the path from where it was held."""
    _, plan = short_plan
    summary, dec, st, ctx = run_with(cell, plan, tmp_path, lambda ctx: _failing_update(ctx, 1), "update")
    k = ctx["k"]
    ex = _fault_event(st, "job.update")
    assert ex["where"].startswith("streamer/test_cycle_survives.py:"), ex
    assert not dec.gun_on[k]  # closed in the failing cycle itself
    assert np.array_equal(dec.q[k], dec.q[k - 1])  # held
    assert summary["state"] == "fault" and summary["faults"][0]["source"] == "job"
    assert "Injected: update failed (injected)" in summary["faults"][0]["text"]
    assert dec.enabled[-1]  # stopped along the path, the drives still enabled
    check_frames(cell, dec, st, k)


def test_an_update_that_keeps_failing_holds_position_then_disables_the_drives(cell, short_plan, tmp_path):
    _, plan = short_plan
    n = cell.update_failure_cycles
    _, dec, st, ctx = run_with(cell, plan, tmp_path, lambda ctx: _failing_update(ctx, 10**9), "update",
                                     extra_cycles=n + 60)
    k = ctx["k"]
    check_frames(cell, dec, st, k)
    assert (dec.q[k:k + n] == dec.q[k - 1]).all()  # held where it was, gun closed (check_frames)
    assert dec.enabled[k + n - 3]  # still enabled before the limit ...
    assert not dec.enabled[k + n + 2:].any()  # ... disabled from it on
    state = ctx["state"]  # the last state snapshot: the fault, named
    assert state["state"] == "fault" and not state["gun"]["on"]
    assert any(f.get("exception", {}).get("type") == "Injected" for f in state["faults"]), state["faults"]
    assert any("disabling the drives" in e["text"] for e in st.io.events if e["kind"] == "fault")
    assert st.cycle.update_failures >= n


def test_commands_taken_by_a_failing_update_are_answered(cell, short_plan, tmp_path):
    """A command that came in with an update that raised gets a reply saying it was not done."""
    import threading

    _, plan = short_plan
    replies = []

    def arm(ctx):
        _failing_update(ctx, 10**9)  # whichever cycle takes the command fails
        port = ctx["st"].port
        threading.Thread(target=lambda: replies.append(port.submit("status", timeout_s=30.0))).start()

    run_with(cell, plan, tmp_path, arm, "update", extra_cycles=5, until=lambda: bool(replies))
    assert replies and not replies[0].ok and "not done" in replies[0].error and "Injected" in replies[0].error


@pytest.mark.parametrize("value", [0, -1, 1.5, "x", True, 100_000])
def test_update_failure_cycles_is_validated(cell_yaml_text, tmp_path, value):
    import yaml

    from ductpaint.cell import ConfigError, load_cell

    data = yaml.safe_load(cell_yaml_text)
    data["update_failure_cycles"] = value
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="update_failure_cycles"):
        load_cell(path)



def test_a_job_that_cannot_describe_itself_is_still_a_fault_in_the_state(cell, short_plan, tmp_path):
    """update and sample both raising for good: the state the cycle hands over says fault, gun closed, and names
    both exceptions; SYNC and heartbeat go on."""
    _, plan = short_plan

    def arm(ctx):
        _failing_update(ctx, 10**9)
        job = ctx["st"].job

        def sample():
            raise Injected("sample failed (injected)")

        job.sample = sample

    _, dec, st, ctx = run_with(cell, plan, tmp_path, arm, "update", extra_cycles=60)
    check_frames(cell, dec, st, ctx["k"])
    state = ctx["state"]
    assert state["state"] == "fault" and not state["gun"]["on"]
    assert (np.abs(np.array(state["q_cmd"]) - dec.q[-1]) <= quantum(cell)).all()  # the held setpoints
    stages = {f["exception"]["stage"] for f in state["faults"]}
    assert {"job.update", "job.sample"} <= stages, state["faults"]
