"""Gun timing and flux following the nozzle speed, as plain data."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ductpaint.plans.synthetic import synthetic_plan
from ductpaint.streamer.gun import GunTiming
from ductpaint.streamer.interface import Command, Inputs
from ductpaint.streamer.job import Job
from ductpaint.streamer.prepared import prepare_plan


@pytest.fixture(scope="module")
def plan(cell):
    return synthetic_plan(cell, duration_s=12.0, rings=2)


def test_commands_lead_the_planned_events_by_the_valve_delays(cell, plan):
    g = GunTiming(plan, cell.gun)
    on, off = plan.gun_events[0], plan.gun_events[1]
    d_on, d_off = cell.gun.valve_on_delay_s, cell.gun.valve_off_delay_s
    assert not g.command(on.t - d_on - 1e-6, 1.0, True).on
    assert g.command(on.t - d_on + 1e-6, 1.0, True).on
    assert g.command(off.t - d_off - 1e-6, 1.0, True).on
    assert not g.command(off.t - d_off + 1e-6, 1.0, True).on
    # at half speed the path covers half as much plan time during the valve delay
    assert not g.command(on.t - d_on / 2 - 1e-6, 0.5, True).on
    assert g.command(on.t - d_on / 2 + 1e-6, 0.5, True).on


def test_flux_follows_the_speed_within_the_range(cell, plan):
    g = GunTiming(plan, cell.gun)
    ev = plan.gun_events[0]
    mid = 0.5 * (plan.gun_events[0].t + plan.gun_events[1].t)
    c = g.command(mid, 0.5, True)
    assert c.on and c.flux_l_min == pytest.approx(0.5 * ev.flux_l_min)
    low = cell.gun.flux_min_l_min / ev.flux_l_min * 0.99
    c = g.command(mid, low, True)
    assert not c.on and c.low_flux and c.planned_on
    hot = dataclasses.replace(cell.gun, flux_max_l_min=ev.flux_l_min * 1.1)
    c = GunTiming(plan, hot).command(mid, 1.2, True)
    assert c.on and c.clipped and c.flux_l_min == pytest.approx(hot.flux_max_l_min)
    c = g.command(mid, 1.0, False)  # retract, fault, free move: closed
    assert not c.on


def test_slow_speed_marks_the_ring_incomplete(cell, plan):
    """At 10 % the follow-the-speed flux is below the gun's range: the gun stays closed, the ring is marked."""
    job = Job(cell)
    q = np.array([0.5 * (j.position_min + j.position_max) for j in cell.joints])
    enabled, t = False, 0.0
    cmds = [Command("load", {"prepared": prepare_plan(plan, cell)}), Command("enable"), Command("speed",
                                                                                                {"percent": 10})]
    events = []
    for k in range(int(200 / cell.period_s)):
        if job.state == "ready":
            cmds = [Command("start")]
        out = job.update(Inputs(t, q, np.zeros_like(q), enabled, False, (), cmds))
        cmds = []
        enabled = enabled or any(r == "enable" for r, _ in out.requests)
        q = out.positions
        events += out.events
        assert not out.gun_on
        t += cell.period_s
        if job.state == "done" or (k > 100 and job.rings_done):
            break
    assert job.rings_done and not job.rings_done[0]["complete"]
    assert "flux below the gun's range" in job.rings_done[0]["reason"]
