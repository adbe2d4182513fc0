"""Figure conventions of the studies: IEEE column sizes, fonts ≥ 7 pt, PNG + PDF + SVG.

Every study figure is built with `new_figure` (a bare `matplotlib.figure.Figure` on the
Agg canvas, so the user's pyplot state stays untouched, at one IEEE column — 3.5 in — or
two — 7.16 in — wide, drawn under `STYLE`) and written with `save_figure`, which writes
the PNG and a PDF and an SVG beside it, each atomically. ``VLMSEARCH_FIGURES=png`` (a comma
list of these formats, PNG among them) writes fewer: the vector copies take about as long
to draw as the PNG, and a quick run or the test suite (tests/conftest.py) has no use for them.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vlmsearch.errors import ConfigError
from vlmsearch.util import atomic_write

__all__ = [
    "DOUBLE_COLUMN_IN",
    "FORMATS",
    "MIN_FONT_PT",
    "SINGLE_COLUMN_IN",
    "STYLE",
    "figure_formats",
    "new_figure",
    "save_figure",
    "small_texts",
    "style",
]

#: IEEE two-column layout: one column and the full text width, in inches.
SINGLE_COLUMN_IN = 3.5
DOUBLE_COLUMN_IN = 7.16
#: The smallest font any text of a study figure uses, at the figure's printed size.
MIN_FONT_PT = 7.0
#: The formats `save_figure` writes (PNG first: the file the reports embed).
FORMATS = ("png", "pdf", "svg")
#: The environment variable that writes a subset of `FORMATS` (`figure_formats`).
FORMATS_ENV = "VLMSEARCH_FIGURES"


def figure_formats() -> tuple[str, ...]:
    """The formats `save_figure` writes: `FORMATS`, or the subset ``$VLMSEARCH_FIGURES``
    names (comma-separated, PNG among them: the reports embed it); `ConfigError` else."""
    raw = os.environ.get(FORMATS_ENV)
    if raw is None or not raw.strip():
        return FORMATS
    names = {x.strip().lower() for x in raw.split(",") if x.strip()}
    if not names <= set(FORMATS) or "png" not in names:
        raise ConfigError(
            f"{FORMATS_ENV}={raw!r}: name formats among {', '.join(FORMATS)}, png among them"
        )
    return tuple(f for f in FORMATS if f in names)


STYLE: Any = {  # rcParams (Any: matplotlib types the keys as literals)
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "legend.title_fontsize": 7,
    "figure.titlesize": 9,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "lines.markersize": 4,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "grid.linewidth": 0.4,
    "pdf.fonttype": 42,  # TrueType in the PDF: the text stays text for the publisher
    "svg.fonttype": "none",
    "svg.hashsalt": "vlmsearch",  # fixed element ids: the same data give the same SVG bytes
}


@contextmanager
def style() -> Iterator[None]:
    """`STYLE` for the figures built inside (rcParams are read when artists are made)."""
    import matplotlib as mpl

    with mpl.rc_context(STYLE):
        yield


def new_figure(width: float, height: float, **kwargs: Any) -> Any:
    """A bare Figure `width` × `height` inches on the Agg canvas (constrained layout)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    kwargs.setdefault("layout", "constrained")
    fig = Figure(figsize=(width, height), **kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: Path | str, *, dpi: int = 300) -> list[Path]:
    """Write `fig` as `path` (a .png) and the same stem as .pdf and .svg (`figure_formats`);
    return the paths."""
    import matplotlib as mpl

    png = Path(path).with_suffix(".png")
    written = []
    with mpl.rc_context(STYLE):
        for fmt in figure_formats():
            target = png.with_suffix(f".{fmt}")
            atomic_write(target, functools.partial(_save, fig, fmt=fmt, dpi=dpi))
            written.append(target)
    return written


def _save(fig: Any, path: Path, *, fmt: str, dpi: int) -> None:
    fig.savefig(path, format=fmt, dpi=dpi, metadata=_metadata(fmt), facecolor="white")


def _metadata(fmt: str) -> dict[str, Any]:
    # no creation dates: the same data give the same PDF/SVG bytes
    if fmt == "pdf":
        return {"CreationDate": None, "ModDate": None}
    if fmt == "svg":
        return {"Date": None}
    return {}


def small_texts(fig: Any, minimum: float = MIN_FONT_PT) -> list[tuple[str, float]]:
    """(text, size) of every visible, non-empty text of `fig` set smaller than `minimum` pt."""
    from matplotlib.text import Text

    fig.canvas.draw()  # tick labels exist only once drawn
    out = []
    for t in fig.findobj(Text):
        if t.get_visible() and t.get_text().strip() and t.get_fontsize() < minimum - 1e-9:
            out.append((t.get_text(), float(t.get_fontsize())))
    return out
