"""The coating's figures (matplotlib): the unrolled film as a PNG, and on given axes. Apart from
:mod:`ductpaint.plans.coating`, so that the film model imports no plotting library (the service computes films)."""

from __future__ import annotations

import math
from pathlib import Path

from ductpaint.plans.coating import Coating, deviation_text, row


def draw_map(fig, ax, coating: Coating, span: float = 0.10) -> None:
    """The unrolled film (station × angle) on matplotlib axes ``ax``, colours over 1 ± ``span``."""
    g = coating.grid
    step = max(1, g.s.size // 1500)
    im = ax.imshow(coating.film[::step].T, origin="lower", aspect="auto", cmap="RdBu_r", vmin=1 - span,
                   vmax=1 + span, extent=(g.s[0], g.s[-1], 0.0, math.degrees(g.theta[-1] + g.dtheta)))
    fig.colorbar(im, ax=ax, label="film / design")
    ax.set_xlabel("station s [m]")
    ax.set_ylabel("section angle θ [°] (0 right, 90 top)")


def figure(coating: Coating, path: str | Path, title: str = "", span: float = 0.10) -> Path:
    """The unrolled film (station × angle) as a PNG, colours over 1 ± ``span``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 4.5))
    draw_map(fig, ax, coating, span)
    st = coating.stats.get("whole")
    if st:
        dev = deviation_text(row("whole", st))
        title = (f"{title}  " if title else "") + f"whole duct: mean {st['mean']:.3f}, {dev}"
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
