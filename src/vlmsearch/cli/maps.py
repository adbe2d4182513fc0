"""Floor-plan commands: `vlmsearch map list|show`.

`show MAP -o map.png` loads a map as `world.map=MAP` would (`world.maps.load_map`) and
draws it: walls dark, free cells white, free cells the default start cannot reach shaded,
the start marked, axes in cells (bottom, left) and metres (top, right). It prints one
summary line: size in cells and metres, free cells, and the connected free regions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import typer

from vlmsearch.cli.checks import check_out_file
from vlmsearch.cli.lazy import command_app
from vlmsearch.util import atomic_write
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.maps import (
    builtin_description,
    builtin_maps,
    default_start,
    free_regions,
    load_map,
)

commands = command_app()

MAP_HELP = (
    "The map: builtin:NAME (see `vlmsearch map list`), a ROS map_server .yaml, a plain "
    ".png/.pgm/.jpg/.bmp image (dark = wall) or a .txt text map ('#' wall, '.' free)."
)


def _metres(v: float) -> str:
    return f"{v:.2f}".rstrip("0").rstrip(".")


def summary(plan: FloorPlan) -> str:
    """One line: name, size in cells and metres, free cells, connected free regions."""
    w, h = plan.shape
    r = plan.resolution
    labels, sizes = free_regions(plan)
    start = default_start(plan)
    head = (
        f"{plan.name}: {w}x{h} cells, {_metres(w * r)} m x {_metres(h * r)} m at "
        f"{_metres(r)} m/cell, {plan.n_free} free cells"
    )
    if len(sizes) == 1:
        return f"{head}, 1 free region (the start {start} reaches every free cell)"
    outside_largest = int(plan.n_free - sizes[0])
    outside_start = int(plan.n_free - sizes[labels[start]])
    return (
        f"{head}, {len(sizes)} free regions: {outside_largest} free cells outside the "
        f"largest, {outside_start} outside the region of the start {start}"
    )


def figure(plan: FloorPlan) -> Any:
    """The map drawn on a bare matplotlib Figure (Agg): see the module docstring."""
    from matplotlib.colors import ListedColormap

    from vlmsearch.study.figures import new_figure

    w, h = plan.shape
    start = default_start(plan)
    labels, _ = free_regions(plan)
    # 0 wall, 1 free and reachable from the start, 2 free but cut off from it
    kind = np.where(plan.free, np.where(labels == labels[start], 1, 2), 0)
    width = 6.0
    height = max(2.0, min(8.0, 0.8 * width * h / w + 1.0))  # the axes take ~80 % of the width
    fig = new_figure(width, height)
    ax = fig.add_subplot()
    cmap = ListedColormap(["#2b2b2b", "#ffffff", "#f4b183"])
    ax.imshow(
        kind.T, origin="lower", extent=(0, w, 0, h), cmap=cmap, vmin=0, vmax=2,
        interpolation="nearest",
    )  # fmt: skip
    ax.plot(start[0] + 0.5, start[1] + 0.5, marker="o", color="#c00000", markersize=4)
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    r = plan.resolution
    ox, oy, yaw = plan.origin
    if yaw:  # a rotated map frame: metres along the map's own axes, from its corner
        ox = oy = 0.0
    top = ax.secondary_xaxis("top", functions=(lambda c: ox + r * c, lambda m: (m - ox) / r))
    right = ax.secondary_yaxis("right", functions=(lambda c: oy + r * c, lambda m: (m - oy) / r))
    top.set_xlabel("x (m)")
    right.set_ylabel("y (m)")
    ax.set_title(plan.name, fontsize=9)
    return fig


@commands.command("show")
def show(
    spec: str = typer.Argument(..., metavar="MAP", help=MAP_HELP),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="PNG file to draw the map to (default: the summary only)."
    ),
    dpi: int = typer.Option(120, min=50, max=600, help="Resolution of the PNG."),
) -> None:
    """Load a floor plan, print a summary line and draw it to a PNG."""
    check_out_file(out, "--out", (".png",))
    plan = load_map(spec)  # a MapError is one line, exit 2, before anything is written
    line = summary(plan)
    if out is not None:
        fig = figure(plan)
        atomic_write(out, lambda p: fig.savefig(p, format="png", dpi=dpi, facecolor="white"))
        line += f"; wrote {out}"
    typer.echo(line)


@commands.command("list")
def list_maps() -> None:
    """List the built-in floor plans: name, size, resolution, free cells, what it is."""
    for name in builtin_maps():
        plan = load_map(f"builtin:{name}")
        w, h = plan.shape
        r = plan.resolution
        typer.echo(
            f"builtin:{name:<10} {w}x{h} cells, {_metres(w * r)} m x {_metres(h * r)} m, "
            f"{plan.n_free} free: {builtin_description(name)}"
        )
