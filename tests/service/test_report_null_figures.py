"""The report's JSON never holds NaN: figures a run cannot give are null."""


def test_figures_a_short_run_cannot_give_are_null_not_nan():
    """A run that painted too little for a region or a spot (0/0) reports null there: found by CI's
    `demo --until 20` then `report` (the 3-D film's thinnest spot of an unpainted duct was NaN)."""
    import math

    from ductpaint.cli.report import _no_nan

    got = _no_nan({"spots": {"thinnest": {"s_m": float("nan"), "theta_deg": 1.0}},
                   "table": [{"min": float("inf"), "mean": 0.5}], "n": 3, "t": (float("-inf"), 2.0)})
    assert got == {"spots": {"thinnest": {"s_m": None, "theta_deg": 1.0}}, "table": [{"min": None, "mean": 0.5}],
                   "n": 3, "t": [None, 2.0]}
    assert not math.isnan(got["table"][0]["mean"])
