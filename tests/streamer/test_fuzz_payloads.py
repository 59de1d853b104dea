"""Damaged Zenoh command payloads (hypothesis, bounded): every query gets one reply, a JSON object with ``ok``,
``state`` and a one-line ``error`` when refused; no handler dies, the service still answers, and nothing moves.
Sent over a real Zenoh session to the streamer, with no plan loaded (so no payload can start a motion)."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from ductpaint.streamer.interface import VERBS

_JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats() | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                                 max_size=4), max_leaves=12)
_KEYS = st.sampled_from(["plan", "percent", "joint", "speed", "", "plan\x00", "percent "])
_PAYLOADS = st.one_of(
    st.none(),
    st.binary(max_size=64),
    _JSON.map(lambda v: json.dumps(v).encode()),
    st.dictionaries(_KEYS, _JSON, max_size=3).map(lambda d: json.dumps(d).encode()),
    st.integers(1, 50_000).map(lambda n: b"[" * n),  # deep nesting, and past the size limit
    st.integers(4000, 9000).map(lambda n: json.dumps({"plan": "a" * n}).encode()),
)
_VERB = st.one_of(st.sampled_from(VERBS), st.text("abcdefghijklmnopqrstuvwxyz_", max_size=8))


def _positions(live) -> list[float]:
    # from the state stream, not a status query: queries beyond the per-session rate are refused as busy
    return live.client.wait(lambda s: s.get("q_act"), 20, "a state with positions")["q_act"]


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(queries=st.lists(st.tuples(_VERB, _PAYLOADS), min_size=1, max_size=3))
def test_damaged_payloads_get_one_clean_reply_each_and_nothing_moves(live, queries):
    before = _positions(live)
    for verb, payload in queries:
        if not verb or verb == "status":
            continue  # an empty segment is another key; status answers with the snapshot, checked below
        r = live.client.cmd(verb, payload)
        assert isinstance(r["ok"], bool) and isinstance(r["state"], str), r
        if not r["ok"]:
            assert isinstance(r["error"], str) and r["error"] and "\n" not in r["error"], r
            assert "Traceback" not in r["error"], r
    assert all(th.is_alive() for th in live.streamer.zio._threads)
    after = _positions(live)
    assert max(abs(a - b) for a, b in zip(after, before, strict=True)) < 1e-9  # nothing moved
    moving = {"approach", "running", "retracting", "rewinding"}
    assert not [e for e in live.client.events if e.get("kind") == "state" and e.get("state") in moving]
