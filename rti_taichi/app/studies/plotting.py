"""Figure helpers shared by the studies: an off-screen Matplotlib figure, the members'
colours, and the atomic PNG write into the study folder.  Each study draws its own
figures (in its module) with these."""
from __future__ import annotations

from pathlib import Path

from ...io import output

T_STAR_LABEL = "t* = t sqrt(g/H)"
N_STAR_LABEL = "growth rate n* = n sqrt(H/g)"


def figure(*args, **kwargs):
    """A Matplotlib Figure on the Agg canvas (no pyplot state, no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def colors(n: int):
    """n colours along viridis (its light end left out: legible on white)."""
    import matplotlib
    cmap = matplotlib.colormaps["viridis"]
    return [cmap(0.85 * j / max(1, n - 1)) for j in range(n)]


def savefig(fig, path: Path) -> Path:
    """The figure as PNG at ``path`` (atomic, recorded as this program's)."""
    return output.save_figure(fig, path, format="png")
