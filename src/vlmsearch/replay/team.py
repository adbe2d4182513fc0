"""Team replays: a self-contained HTML viewer and an animated GIF of a team episode.

Every robot has its own colour (`ROBOT_COLOURS`): its cell, its trail so far, its sensor
footprint (field of view, Chebyshev radius R) and the H-step path it chose at that step.
The map underneath is the occupancy belief the trace recorded (the shared one under full
sharing, else the declaring — or first — robot's); the identity posterior is listed beside
it. Ground truth (the candidates, the target ringed) is drawn only behind a toggle in the
HTML and always in the GIF's legend-free frames, faintly. On a map (the header's ``map``)
the walls are drawn dark (`WALL_RGB`) and each robot's field of view is the cells it sees
(line of sight, `world.visibility`) inside its dashed sensor reach; on the open grid the
page and the frames are those of before. No network: data and script
are inline. The page mirrors its state in ``body[data-step]`` and ``[data-robot]``
elements so a test (or a headless browser) can check it.

Every consumer reads the trace through `team_checks.check_team_trace` (a trace is
untrusted input): the page embeds the data as one escaped JSON block, fills its template
in one pass and builds its DOM without innerHTML; cells shrink on large grids so the
canvas and the GIF frames stay bounded.
"""

from __future__ import annotations

import html
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vlmsearch.env.render import WALL_RGB
from vlmsearch.records import decode_occupancy
from vlmsearch.replay.html import fill_template, script_json
from vlmsearch.replay.team_checks import check_team_trace, team_floor_plan
from vlmsearch.world.visibility import visibility

__all__ = [
    "ROBOT_COLOURS",
    "occupancy_colours",
    "team_frames",
    "write_team_gif",
    "write_team_html",
]

#: Largest side, in pixels, of the team viewer's canvas and of a GIF frame: on a large grid
#: the cells shrink (to 1 px at least) instead of the picture growing without bound.
MAX_PAGE_PX = 2400
MAX_FRAME_PX = 1200


#: One colour per robot (cycled beyond eight).
ROBOT_COLOURS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#e377c2",
    "#8c564b",
)


def _data(
    header: dict[str, Any], steps: list[dict[str, Any]], cell: int, max_px: int
) -> dict[str, Any]:
    w, h = check_team_trace(header, steps)  # every consumer reads a checked trace
    preset = header["preset"]
    truth = header["scenario"]
    plan = team_floor_plan(header)
    extra: dict[str, Any] = {}
    if plan is not None:  # only on a map: the open grid's data (and page) stay as before
        vis = visibility(plan, int(preset["sensor"]["radius"]))
        extra = {
            "map": {"name": plan.name, "free": header["map"]["free"], "n_free": plan.n_free},
            "views": [[vis.cells(tuple(p)).tolist() for p in s["positions"]] for s in steps],
        }
    return {
        "width": w,
        "height": h,
        "radius": int(preset["sensor"]["radius"]),
        "cell": max(1, min(cell, max_px // max(w, h))),
        "colours": list(ROBOT_COLOURS),
        "steps": steps,
        "prior": float(preset["world"]["n_candidates"]) / (w * h),
        "truth": {"target_id": truth["target_id"], "candidates": truth["candidates"]},
    } | extra


def write_team_html(
    header: dict[str, Any], steps: list[dict[str, Any]], path: Path | str, *, cell: int = 24
) -> Path:
    """Write the team viewer for a team trace (header and steps as `records.team_view` lays out)."""
    data = _data(header, steps, cell, MAX_PAGE_PX)
    cell = data["cell"]
    k = len(steps[0]["positions"])
    legend = "".join(
        f'<div data-robot="{i}"><span class="sw" style="background:{ROBOT_COLOURS[i % 8]}">'
        f"</span>robot {i}</div>"
        for i in range(k)
    )
    res = header.get("result", {})
    title = html.escape(
        f"{k} robots, sharing {res.get('sharing', '?')}, {res.get('planning', '?')} planning, "
        f"seed {header.get('seed')}: {'converged' if res.get('converged') else 'not converged'}"
        f" after {res.get('steps')} steps ({'correct' if res.get('correct') else 'wrong'})"
    )
    template = resources.files("vlmsearch.replay").joinpath("team_viewer.html")
    fills = {  # one pass: a title equal to "__DATA__" stays the title
        "__TITLE__": title,
        "__LAST__": str(len(steps) - 1),
        "__PX__": str(data["width"] * cell),
        "__PY__": str(data["height"] * cell),
        "__LEGEND__": legend,
        "__DATA__": script_json(data),
    }
    page = fill_template(template.read_text(encoding="utf-8"), fills)
    out = Path(path)
    out.write_text(page, encoding="utf-8")
    return out


def occupancy_colours(p: np.ndarray, prior: float) -> np.ndarray:
    """uint8 RGB of occupancy probabilities on the viewer's log scale (white = explored and
    empty, light blue = the prior, orange to dark red = probably occupied)."""

    def t(x: np.ndarray | float) -> np.ndarray:
        return np.clip((np.log10(np.maximum(x, 1e-3)) + 3.0) / 3.0, 0.0, 1.0)

    v0 = float(t(prior))
    stops = [0.0, v0, v0 + 0.45 * (1 - v0), v0 + 0.8 * (1 - v0), 1.0]  # as `html.colormap`
    rgb = [(255, 255, 255), (191, 211, 234), (253, 174, 107), (230, 85, 13), (127, 0, 0)]
    v = t(p)
    out = np.stack([np.interp(v, stops, [c[i] for c in rgb]) for i in range(3)], axis=-1)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _rgb(hexcol: str) -> tuple[int, int, int]:
    return (int(hexcol[1:3], 16), int(hexcol[3:5], 16), int(hexcol[5:7], 16))


def team_frames(
    header: dict[str, Any],
    steps: list[dict[str, Any]],
    *,
    cell: int = 12,
    which: list[int] | None = None,
) -> list[np.ndarray]:
    """RGB frames of the steps `which` (default: every step): belief map, every robot's
    trail, field of view and path."""
    from PIL import Image, ImageDraw

    d = _data(header, steps, cell, MAX_FRAME_PX)
    w, h, r, cell = d["width"], d["height"], d["radius"], d["cell"]
    plan = team_floor_plan(header)
    walls = None if plan is None else ~plan.free.T[::-1]  # (H, W), top row y = H - 1
    frames = []
    for k in range(len(steps)) if which is None else which:
        s = steps[k]
        occ = decode_occupancy(s["occupancy"], (w, h))  # (H, W), row y
        rgb = occupancy_colours(occ[::-1], d["prior"])
        if walls is not None:
            for i, cells in enumerate(d["views"][k]):  # each robot's cells in view, tinted
                tint = np.array(_rgb(ROBOT_COLOURS[i % len(ROBOT_COLOURS)]), dtype=float)
                at = (h - 1 - np.asarray(cells)[:, 1], np.asarray(cells)[:, 0])
                rgb[at] = np.rint(0.7 * rgb[at] + 0.3 * tint).astype(np.uint8)
            rgb[walls] = WALL_RGB
        img = Image.fromarray(rgb).resize((w * cell, h * cell), Image.Resampling.NEAREST)
        dr = ImageDraw.Draw(img)

        def px(c: list[int]) -> tuple[float, float]:
            return (c[0] * cell + cell / 2, (h - 1 - c[1]) * cell + cell / 2)

        for i, p in enumerate(s["positions"]):
            colour = _rgb(ROBOT_COLOURS[i % len(ROBOT_COLOURS)])
            x0, y0 = (p[0] - r) * cell, (h - 1 - p[1] - r) * cell
            dr.rectangle(
                [x0, y0, x0 + (2 * r + 1) * cell - 1, y0 + (2 * r + 1) * cell - 1],
                outline=colour,
                width=2,
            )
            trail = [px(steps[j]["positions"][i]) for j in range(k + 1)]
            if len(trail) > 1:
                dr.line(trail, fill=colour, width=2)
            if s["paths"][i]:
                dr.line([px(p), *(px(q) for q in s["paths"][i])], fill=colour, width=1)
                for q in s["paths"][i]:
                    cxy = px(q)
                    dr.ellipse([cxy[0] - 2, cxy[1] - 2, cxy[0] + 2, cxy[1] + 2], fill=colour)
            c = px(p)
            dr.ellipse(
                [c[0] - cell * 0.4, c[1] - cell * 0.4, c[0] + cell * 0.4, c[1] + cell * 0.4],
                fill=colour,
            )
        frames.append(np.asarray(img.convert("RGB")))
    return frames


def write_team_gif(
    header: dict[str, Any],
    steps: list[dict[str, Any]],
    path: Path | str,
    *,
    fps: float = 5.0,
    max_frames: int = 150,
) -> Path:
    """Write the team replay as an animated GIF (every step, thinned to `max_frames`)."""
    from PIL import Image

    check_team_trace(header, steps)  # before the frame count is read from it
    stride = max(1, -(-len(steps) // max_frames))
    idx = list(range(0, len(steps), stride))
    if idx[-1] != len(steps) - 1:
        idx.append(len(steps) - 1)  # the last step is always shown
    # only the frames shown are drawn (a trail reads the earlier steps' positions, not frames)
    imgs = [Image.fromarray(f) for f in team_frames(header, steps, which=idx)]
    out = Path(path)
    imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return out
