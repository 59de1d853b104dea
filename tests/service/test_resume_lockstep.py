"""The resume hook of the job (``Job.restore`` + ``resume`` in ``stopped``) in lock-step virtual time, on the
simulated drives: deterministic, whatever the machine's load. The process-level test is
test_service_resume.py."""

from __future__ import annotations

import numpy as np
from svc_harness import ROOT

from ductpaint.cell import load_cell
from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.service.runner import Streamer
from ductpaint.service.sim_rig import boot_sim
from ductpaint.streamer.interface import Command
from ductpaint.streamer.prepared import prepare_plan


def _run(cell, plan, script, until, initial=None, restore=None, max_s=120.0):
    rig = boot_sim(cell, initial_positions=initial)
    events: list[dict] = []
    trace: list[tuple[str, float, bool]] = []
    try:
        st = Streamer(rig.cell, rig.drivers, sim=rig.sim, zenoh=False, on_event=events.append, script=script)
        if restore is not None:
            st.job.restore(prepare_plan(plan, rig.cell), *restore)

        def watch(job):
            trace.append((job.state, job.ts.state.s if job.ts else 0.0, job._gun_on))
            return until(job)

        st.run(watch, max_job_s=max_s)
        job = st.job
        st.close()
    finally:
        rig.close()
    return job, events, trace


def test_restore_and_resume_paint_only_the_rings_not_done():
    cell = load_cell(ROOT / "config" / "cell.yaml")
    plan = synthetic_plan(cell, duration_s=9.0, rings=3, name="short", fraction=0.12)
    ring1 = next(s for s in plan.segments if s.ring == 1)
    prepared = prepare_plan(plan, cell)
    sent = {"start": False}

    def first(job, t):
        if t == 0.0:
            return [Command("load", {"prepared": prepared}), Command("enable")]
        if job.state == "ready" and not sent["start"]:
            sent["start"] = True
            return [Command("start")]
        return []

    mid = 0.5 * (ring1.t_start + ring1.t_end)
    job, events, _ = _run(cell, plan, first, lambda j: j.ts is not None and j.state == "running"
                          and j.ts.state.s >= mid)
    assert [e["ring"] for e in events if e["kind"] == "ring_done" and e["complete"]] == [0]
    s_crash, q_crash = job.ts.state.s, job.q_act.copy()
    done = [dict(r) for r in job.rings_done]

    sent2 = {"enable": False, "resume": False}

    def second(job, t):
        if not sent2["enable"]:
            sent2["enable"] = True
            return [Command("enable")]
        if job.state == "stopped" and not sent2["resume"]:
            sent2["resume"] = True
            return [Command("resume")]
        return []

    info = {"plan": plan.name, "plan_time_s": s_crash, "rings_done": [0]}
    job2, events2, trace = _run(cell, plan, second, lambda j: j.state in ("done", "fault"), initial=q_crash,
                                restore=(s_crash, done, info))
    assert job2.state == "done", job2.faults
    started = [e["ring"] for e in events2 if e["kind"] == "ring_start"]
    assert started == [1, 2]  # ring 0 is never painted again
    assert [r["ring"] for r in job2.rings_done if r["complete"]] == [0, 1, 2]
    rewind = [e for e in events2 if e["kind"] == "rewind"]
    assert len(rewind) == 1 and rewind[0]["ring"] == 1 and rewind[0]["to_plan_time"] < ring1.t_start
    # while rewinding the path only goes back and the gun stays closed
    rew = [(s, gun) for state, s, gun in trace if state == "rewinding"]
    assert rew and not any(g for _, g in rew)
    s_rew = np.array([s for s, _ in rew])
    assert np.all(np.diff(s_rew) <= 1e-12) and s_rew[0] <= s_crash + 1e-9
    # the gun opened only inside the rings still to paint
    gun_on = [e["plan_time"] for e in events2 if e["kind"] == "gun" and e["on"]]
    rings = {s.ring: s for s in plan.segments if s.kind == "ring"}
    assert len(gun_on) == 2
    assert all(rings[k].t_start - 0.1 < s < rings[k].t_end for s, k in zip(gun_on, (1, 2), strict=True))
    assert job2.interrupted is None
