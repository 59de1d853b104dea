"""The jog pendant's logic without a terminal: key events and time in, ``cmd/jog`` bodies out; and its view."""

from __future__ import annotations

import itertools
import subprocess
import sys

from rich.console import Console

from ductpaint.cli.jog import FIRST_HOLD_S, REPEAT_HOLD_S, SEND_S, Pendant, parse_keys, view

NAMES = tuple(f"j{i}" for i in range(1, 11))


def _sent_between(p: Pendant, t0: float, t1: float, keys=()) -> list[tuple[float, dict]]:
    """Tick every 10 ms from t0 to t1, pressing ``keys`` ((time, key) pairs) on the way."""
    keys = sorted(keys)
    out, t = [], t0
    while t <= t1 + 1e-9:
        while keys and keys[0][0] <= t + 1e-9:
            p.key(keys.pop(0)[1], t)
        body = p.tick(t)
        if body is not None:
            out.append((round(t, 3), body))
        t = round(t + 0.01, 3)
    return out


def test_parse_keys_reads_arrows_digits_and_commands():
    assert parse_keys(b"\x1b[A\x1b[B\x1bOC\x1b[D3+-\t q\x03xsb") == [
        "up", "down", "right", "left", "3", "faster", "slower", "next", "stop", "quit", "quit", "spray", "boom"]


def test_a_held_key_repeats_the_jog_and_its_release_stops_it():
    p = Pendant(NAMES)
    p.key("4", 0.0)
    # press at 1.0, the terminal's repeats from 1.5 every 33 ms until 3.0, then nothing (released)
    presses = [(1.0, "up")] + [(1.5 + k * 0.033, "up") for k in range(46)]
    sent = _sent_between(p, 0.0, 5.0, presses)
    times = [t for t, _ in sent]
    assert all(b == {"joint": "j4", "direction": 1, "speed_percent": 50.0} for _, b in sent)
    assert times[0] == 1.0 and max(b - a for a, b in itertools.pairwise(times)) <= SEND_S + 0.011
    last_repeat = presses[-1][0]
    assert last_repeat < times[-1] <= last_repeat + REPEAT_HOLD_S  # nothing after the release's hold


def test_a_single_tap_jogs_only_for_the_first_hold():
    p = Pendant(NAMES)
    sent = _sent_between(p, 0.0, 3.0, [(1.0, "down")])
    assert sent and sent[0][1]["direction"] == -1 and sent[-1][0] <= 1.0 + FIRST_HOLD_S


def test_joint_choice_speed_and_refusal():
    p = Pendant(NAMES)
    p.key("0", 0.0)
    assert p.joint == 9
    for _ in range(3):  # j10, the nozzle along the spray axis, along the boom axis, j1 again
        p.key("next", 0.0)
    assert p.joint == 0
    for _ in range(10):
        p.key("faster", 0.0)
    assert p.percent == 100.0
    for _ in range(20):
        p.key("slower", 0.0)
    assert p.percent == 10.0
    p.key("right", 1.0)
    assert p.tick(1.0) == {"joint": "j1", "direction": 1, "speed_percent": 10.0}
    p.refused("jog is not possible in state running (possible in: idle, ready, stopped)")
    assert p.tick(1.2) is None and p.message.startswith("jog is not possible")  # no more until a new press
    assert p.key("stop", 1.3) == "stop" and p.key("quit", 1.4) == "quit"


def test_the_nozzle_jogs_are_picked_by_s_and_b():
    p = Pendant(NAMES)
    p.key("spray", 0.0)
    p.key("down", 0.0)
    assert p.tick(0.0) == {"axis": "spray", "direction": -1, "speed_percent": 50.0}
    p.key("boom", 0.1)
    p.key("up", 0.2)
    assert p.tick(0.2) == {"axis": "boom", "direction": 1, "speed_percent": 50.0}
    p.key("next", 0.3)
    assert p.joint == 0  # round again to j1


def test_picking_another_joint_while_jogging_stops_sending():
    p = Pendant(NAMES)
    p.key("up", 0.0)
    assert p.tick(0.0) is not None
    p.key("5", 0.05)
    assert p.tick(0.2) is None


def test_the_view_shows_positions_limits_and_homing(cell):
    p = Pendant(cell.joint_names)
    p.key("2", 0.0)
    p.key("up", 0.0)
    state = {"state": "jogging", "q_act": [0.5 + i * 0.01 for i in range(10)],
             "homing": {"j1": "homed", "j4": "absolute"}}
    console = Console(record=True, width=120)
    console.print(view(p, cell, state))
    text = console.export_text()
    assert "state jogging" in text and "0.5100 m" in text and "1.25" in text and "-1.74533" in text
    assert "homed" in text and "▶ +" in text


def test_the_pendant_needs_a_terminal():
    p = subprocess.run([sys.executable, "-m", "ductpaint.cli", "jog", "--cell", "config/cell.yaml"],
                       capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60)
    assert p.returncode == 2 and p.stderr == "ductpaint: jog: the pendant needs a terminal (stdin is not a tty)\n"


def test_a_bad_speed_is_bad_input():
    p = subprocess.run([sys.executable, "-m", "ductpaint.cli", "jog", "--cell", "config/cell.yaml", "--speed", "500"],
                       capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60)
    assert p.returncode == 2
    assert p.stderr == "ductpaint: jog: --speed 500: must be 10-100 (% of each joint's jog speed)\n"
