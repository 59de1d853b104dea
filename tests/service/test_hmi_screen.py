"""The operator's screen without a browser: the page per role, the checks of a command from the page, the film
model fed with the states of a job, and ``ductpaint hmi``'s bad input."""

from __future__ import annotations

import math
import socket
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from svc_harness import PY, ROOT, env

from ductpaint.hmi.bridge import Role
from ductpaint.hmi.film import FilmView
from ductpaint.hmi.server import command_args, own_host, page


def test_the_controls_are_in_the_page_only_for_an_identity_that_may_command():
    op = page(Role.OPERATOR, "ductpaint/cell1")
    assert 'id="controls"' in op and "STOP" in op and 'id="speed-slider"' in op and 'min="10" max="120"' in op
    for role in (Role.MONITOR, Role.UNKNOWN):
        html = page(role, "ductpaint/cell1")
        assert "controls" not in html and "<button" not in html and "STOP" not in html
        assert f'data-role="{role}"' in html and 'id="wall"' in html and 'id="events"' in html


def test_commands_come_only_to_a_name_of_this_machine():
    for host in ("127.0.0.1:8080", "localhost:8080", "[::1]:8080", "192.168.1.20", socket.gethostname()):
        assert own_host(host), host
    for host in ("evil.example", "evil.example:8080", "", "127.0.0.1.evil.example:80"):
        assert not own_host(host), host


def test_a_command_from_the_page_is_checked_before_it_is_sent():
    assert command_args("speed", b'{"percent": 80}') == {"percent": 80}
    assert command_args("stop", b"") == {} and command_args("reset", b'{"joint": "j7"}') == {"joint": "j7"}
    for verb, body, why in (("load", b'{"plan": "x"}', "unknown command 'load'"),
                            ("speed", b'{"percent": true}', "10 to 120"),
                            ("speed", b"{}", "10 to 120"),
                            ("start", b'{"force": 1}', "unknown key 'force'"),
                            ("start", b"[1]", "JSON object"),
                            ("reset", b'{"joint": 7}', "joint name")):
        with pytest.raises(ValueError, match=why):
            command_args(verb, body)
    with pytest.raises(ValueError):
        command_args("start", b"{not json")


@settings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_the_speed_is_taken_only_from_10_to_120_percent(pct):
    body = f'{{"percent": {pct!r}}}'.replace("nan", "NaN").replace("inf", "Infinity").encode()
    if math.isfinite(pct) and 10 <= pct <= 120:
        assert command_args("speed", body) == {"percent": pct}
    else:
        with pytest.raises(ValueError, match="10 to 120"):
            command_args("speed", body)


def _feed(v: FilmView, dt: float = 0.04, gun_events: bool = True, speed: float = 1.0, lost=None,
          plan_times: bool = True, events_late_s: float = 0.0):
    """Feed ``v`` what a job of its plan would publish at ``speed`` (the override): a state every ``dt`` of
    service time (the plan's joints, the gun as the plan switches it, its flux following the speed) and the gun
    events (their flux the plan's, as the valve opened); yields the film after every update. ``lost``: a random
    generator that loses runs of states as a busy screen does (the gun events, sent reliably, all arrive);
    ``plan_times``: the states carry their plan time, as the service's do; ``events_late_s``: the gun events come
    this much after the states of their time (another subscription, a busy screen)."""
    plan = v.plan
    traj = plan.trajectory()
    events = sorted(plan.gun_events, key=lambda e: e.t)
    k = 0
    gap = 0
    for t_service in np.arange(0.0, plan.duration_s / speed, dt):
        t = t_service * speed  # plan time
        while k < len(events) and events[k].t <= t - events_late_s * speed:
            if gun_events:
                v.gun_event(events[k].t / speed, events[k].on, events[k].flux_l_min)
            k += 1
        if lost is not None and gap == 0 and lost.random() < 0.1:
            gap = int(lost.integers(1, 13))  # up to 12 states (0.48 s) in a row
        if gap:
            gap -= 1
            yield None
            continue
        seg = next(s for s in plan.segments if s.t_start <= t < s.t_end)
        now = sum(1 for e in events if e.t <= t)  # the gun as the state reports it, in time
        gun = {"on": bool(now and events[now - 1].on),
               "flux_l_min": events[now - 1].flux_l_min * speed if now else 0.0}
        state = {"t": round(float(t_service), 6), "state": "running", "plan": plan.name, "segment": seg.kind,
                 "ring": seg.ring, "pass": seg.pass_, "q_act": traj.sample_many(np.array([t]))[0][0].tolist(),
                 "gun": gun, "rings_done": sum(1 for r in plan.rings if r.t_end <= t)}
        if plan_times:
            state["plan_time_s"] = round(float(t), 6)
        if v.add_state(state) and v.update():
            yield v.film()
        yield None


def test_a_plan_without_its_duct_gets_its_rings_by_plan_time(cell_dir):
    v = FilmView.open(cell_dir.plan)  # a synthetic plan: no made_by record of a duct
    assert "no unrolled wall" in v.note and v.layout["duct"] is None
    assert [(r["ring"], "pts" in r) for r in v.layout["rings"]] == [(0, False), (1, False), (2, False)]
    assert not any(_feed(v))  # no film without a duct
    seg = v.plan.rings[1]
    ring1 = {"segment": "ring", "ring": seg.ring, "rings_done": 1}
    assert v.ring_status(ring1) == {0: "painted", 1: "in progress", 2: "to do"}
    v.ring_done(1, True)
    assert v.ring_status({"rings_done": 1}) == {0: "painted", 1: "painted", 2: "to do"}


@pytest.mark.slow
def test_the_film_is_predicted_ring_by_ring_from_the_executed_states(tiny_plan):
    v = FilmView.open(tiny_plan)
    n = len(v.plan.rings)
    n_a = sum(1 for r in v.plan.rings if r.pass_ == "A")
    assert v.note is None and v.layout["duct"]["length_m"] == 0.35 and len(v.layout["rings"]) == n >= 4
    films = [f for f in _feed(v) if f is not None]
    assert [f["version"] for f in films] == list(range(1, n + 1))  # one update per ring
    last = films[-1]
    # both passes painted: the film on the judged band is the design film within the tolerance (the plan's
    # own prediction from its joints: ±6 %)
    assert 0.95 <= last["mean"] <= 1.05 and last["in_tolerance"] > 0.95
    assert last["thin_share"] < 0.05 and last["thick_share"] < 0.05
    assert 0.9 < last["spots"]["thinnest"]["film"] <= last["spots"]["thickest"]["film"] < 1.1
    # after pass A alone the film is about half the design, and nothing is judged yet: the design film is due
    # only where both passes painted
    import base64

    after_a = films[n_a - 1]
    assert after_a["spots"] is None and after_a["band_m"] is None
    film = np.frombuffer(base64.b64decode(after_a["image"]["film"]), np.uint8)
    painted = (film[film > 0] - 1) / 254 * 2.0  # the image's bytes: film 0 … FILM_SPAN (2)
    assert 0.3 < np.median(painted) < 0.7
    assert not np.frombuffer(base64.b64decode(after_a["image"]["flags"]), np.uint8).any()
    # at the end both passes painted between pass B's first and last ring centres (s 0.066 and 0.264 m), within
    # the edge bands (0.05 m of the 0.35 m): that band is judged
    assert 0.05 <= last["band_m"][0] <= 0.07 and 0.19 < last["band_m"][1] <= 0.30
    # the job ran as planned, so its film is the plan's own (Planner I's 1-D model on the plan's knots), here
    # judged on the same band
    from ductpaint.hmi.film import GRID_M
    from ductpaint.plans.coating import WallGrid
    from ductpaint.plans.planfilm import predicted_film

    planned = predicted_film(v.plan, v.duct, v.process, v.robot, v.design_m, WallGrid.for_duct(v.duct, GRID_M))
    rows = (planned.grid.s >= last["band_m"][0]) & (planned.grid.s <= last["band_m"][1])
    assert abs(last["spots"]["thinnest"]["film"] - planned.film[rows].min()) < 0.01
    assert abs(last["spots"]["thickest"]["film"] - planned.film[rows].max()) < 0.01
    # at 120 % the flux follows the speed (the states say so; the gun events keep the flux the valve opened
    # with): the same film
    fast = [f for f in _feed(FilmView.open(tiny_plan), speed=1.2) if f is not None][-1]
    for spot in ("thinnest", "thickest"):
        assert abs(fast["spots"][spot]["film"] - last["spots"][spot]["film"]) < 0.01, (fast["spots"], last["spots"])
    # the strokes start and end where the valve did (the gun events), not at the state after: without the
    # events the seams where the rings start and end are worse
    coarse = [f for f in _feed(FilmView.open(tiny_plan), gun_events=False) if f is not None][-1]
    spread = last["spots"]["thickest"]["film"] - last["spots"]["thinnest"]["film"]
    assert spread < coarse["spots"]["thickest"]["film"] - coarse["spots"]["thinnest"]["film"]
    # states lost in runs of up to 0.48 s (about 40 % of them; seeded draws): between the states it got, the screen
    # follows the plan's path at the states' plan times, so the film is the one of every state (a straight line in
    # joint space across the gaps missed it by up to 0.013 in these draws)
    for seed in range(3):
        gappy = [f for f in _feed(FilmView.open(tiny_plan), lost=np.random.default_rng(seed)) if f is not None][-1]
        for spot in ("thinnest", "thickest"):
            assert abs(gappy["spots"][spot]["film"] - last["spots"][spot]["film"]) < 0.002, (seed, gappy["spots"])
    # the gun events 1 s behind the states: a ring is deposited once its gun-off event is in, not 0.3 s after the
    # job left it with the valve still open in the screen's record (a thick seam of 1.755 seen under load)
    late = [f for f in _feed(FilmView.open(tiny_plan), events_late_s=1.0) if f is not None][-1]
    for spot in ("thinnest", "thickest"):
        assert abs(late["spots"][spot]["film"] - last["spots"][spot]["film"]) < 0.002, late["spots"]


def _hmi(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "ductpaint.cli", "hmi", *args], capture_output=True, text=True, timeout=60,
                          env=env(), cwd=ROOT)


def test_bad_input_to_ductpaint_hmi_is_one_line_and_exit_2(cell_dir):
    cell = str(cell_dir.cell_file)
    cred = str(cell_dir.cred["operator"])
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for argv, why in ((["--listen", "localhost"], "expected HOST:PORT"),
                          (["--listen", "127.0.0.1:99999"], "expected HOST:PORT"),
                          (["--listen", f"127.0.0.1:{port}"], "cannot listen there"),
                          (["--credentials", "/nonexistent/cred"], "does not exist")):
            p = _hmi("--cell", cell, "--credentials", cred, *argv)
            assert p.returncode == 2, (argv, p.stderr)
            lines = p.stderr.strip().splitlines()
            assert len(lines) == 1 and why in lines[0] and "Traceback" not in p.stderr, (argv, p.stderr)
