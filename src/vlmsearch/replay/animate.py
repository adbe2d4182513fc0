"""The replay as an animation for slides and papers: GIF with Pillow, MP4 with PyAV if installed.

Each frame (matplotlib, Agg) shows what the HTML viewer shows, condensed: the map
(occupancy belief, trail, field of view, chosen path, discovered candidates), the
latest VLM image and answer, the identity posterior with η, the chosen path's
α·I_sp + β·I_sem, and the entropies over time with the current step and the step of
convergence marked. On a map (the trace header's ``map``) the walls are drawn dark
(`WALL_COLOUR`, the HTML viewer's) and the cells in line of sight are shaded inside the
dashed sensor reach, y up as in the map's image; on the open grid the frames are those of
before. A 3D episode (steps with ``first_person``) shows the robot's panorama with the
detector's boxes above a smaller map. Long episodes are thinned to at most `max_frames` frames
(`frame_steps`); the last frame is always included and held for two seconds.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

import numpy as np

from vlmsearch.records import StepRecord
from vlmsearch.replay.html import P_MIN, colormap
from vlmsearch.replay.images import QueryImages, query_images
from vlmsearch.replay.trace import Replay, ReplayError
from vlmsearch.world.visibility import visibility

__all__ = [
    "DEFAULT_MAX_FRAMES",
    "WALL_COLOUR",
]

ANIMATION_SUFFIXES = (".gif", ".mp4")
DEFAULT_MAX_FRAMES = 150
#: Frame size in inches at `_DPI`: 960 x 540 px (even sides, as H.264 needs).
_FIGSIZE, _DPI = (10.0, 5.625), 96
_HOLD_LAST_MS = 2000
_RECENT = 25  # moves drawn at full strength in the trail
#: Wall cells of a floor plan (the HTML viewer's colour).
WALL_COLOUR = "#1f2937"
#: The cells in view on a map: the field of view's blue, a little stronger.
_VIEW_RGBA = (0.11, 0.31, 0.85, 0.22)


def frame_steps(
    n_steps: int, *, stride: int | None = None, max_frames: int = DEFAULT_MAX_FRAMES
) -> list[int]:
    """Steps to draw out of 0..n_steps-1: every `stride`-th, always ending on the last step.

    Without a stride, the smallest one that fits `max_frames`; a stride too fine for
    `max_frames` is coarsened the same way.
    """
    if n_steps < 1:
        raise ReplayError("the trace has no steps to animate")
    if max_frames < 2:
        raise ReplayError("max_frames must be at least 2")
    if stride is not None and stride < 1:
        raise ReplayError("the frame stride must be at least 1")
    if stride is None:
        stride = max(1, math.ceil((n_steps - 1) / (max_frames - 1)))
    steps = list(range(0, n_steps, stride))
    if steps[-1] != n_steps - 1:
        steps.append(n_steps - 1)
    if len(steps) > max_frames:  # an explicit stride that is too fine: thin again
        return frame_steps(n_steps, max_frames=max_frames)
    return steps


class _Painter:
    """Draws frame t of a replay on one reused matplotlib figure (Agg, blitted).

    Everything that does not change (axes, ticks, the entropy curves, titles) is drawn
    once and kept as a background; each frame restores it and redraws only the
    animated artists — tick and text layout would otherwise dominate the time.
    """

    def __init__(self, replay: Replay, images: QueryImages) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import Colormap, LinearSegmentedColormap, LogNorm
        from matplotlib.figure import Figure
        from matplotlib.patches import Rectangle

        self.r, self.images = replay, images
        w, h = replay.shape
        s = replay.steps
        self.T = len(s) - 1
        n = replay.n_total
        prior = n / (w * h) if n else 0.01
        cm = colormap(prior)
        cmap: Colormap = LinearSegmentedColormap.from_list(
            "occupancy", [(float(a), c) for a, c in cm["stops"]]
        )
        # discovery order -> c1, c2, ... (the viewer's labels)
        self.label: dict[tuple[int, int], str] = {}
        for rec in s:
            for k, _ in rec.posterior.candidates:
                self.label.setdefault(k, f"c{len(self.label) + 1}")
        self.max_pi = [replay.max_pi(t) for t in range(len(s))]
        self.confident = replay.confident_step()
        last, self.last_query = -1, []
        for t, rec in enumerate(s):
            last = t if rec.queries else last
            self.last_query.append(last)
        params = replay.planner_params
        self.alpha, self.beta = params.get("alpha"), params.get("beta")
        anim: list[Any] = []

        def animated(artist: Any) -> Any:
            artist.set_animated(True)
            anim.append(artist)
            return artist

        fig = Figure(figsize=_FIGSIZE, dpi=_DPI, facecolor="white")
        self.canvas = FigureCanvasAgg(fig)  # Agg only: no GUI backend, no global pyplot state
        self.fig = fig
        planner = replay.header.planner
        cond = (
            f"EIG α={self.alpha:g}, β={self.beta:g}"
            if planner == "eig" and self.alpha is not None
            else f"{planner} planner"
        )
        preset = replay.preset.get("name", "")
        fig.text(
            0.01,
            0.975,
            f"{preset} seed {replay.header.seed} · {cond} · target "
            f"“{replay.description_text}” · stop when max π ≥ η = {replay.eta:g}",
            fontsize=10,
            weight="bold",
            va="top",
        )
        self.t_status = animated(fig.text(0.01, 0.925, "", fontsize=9, va="top"))

        # -- a 3D episode's panorama above the map (the grid's frames are those of before) --
        self.fp = [rec.first_person for rec in s]
        self.pano = None
        if any(fp is not None for fp in self.fp):
            ax_pano = fig.add_axes((0.01, 0.70, 0.50, 0.19))
            ax_pano.set_xticks([])
            ax_pano.set_yticks([])
            first = next(fp for fp in self.fp if fp is not None)
            pw, ph = first.views * first.width, first.height
            self.pano = animated(
                ax_pano.imshow(np.zeros((ph, pw, 3), np.uint8), interpolation="nearest")
            )
            ax_pano.set_xlim(-0.5, pw - 0.5)
            ax_pano.set_ylim(ph - 0.5, -0.5)
            for seam in range(1, first.views):
                ax_pano.axvline(seam * first.width - 0.5, color="white", lw=0.8, ls=":")
            most = max(len(fp.boxes) for fp in self.fp if fp is not None)
            self.pano_boxes = [
                animated(
                    ax_pano.add_patch(
                        Rectangle((0, 0), 1, 1, fill=False, ec="#facc15", lw=1.5, visible=False)
                    )
                )
                for _ in range(most)
            ]
            ax_pano.set_title("first-person panorama, detector boxes", fontsize=8, pad=2)
        map_box = (0.01, 0.03, 0.50, 0.84) if self.pano is None else (0.01, 0.03, 0.50, 0.62)

        # -- map ------------------------------------------------------------------------------
        ax = fig.add_axes(map_box)
        self.ax_map = ax
        occ0 = replay.occupancy(0)
        plan = replay.floor_plan
        # (H, W) row y, as the occupancy image; None on the open grid (nothing masked)
        self.walls = None if plan is None else ~plan.free.T
        self.vis = None if plan is None else visibility(plan, replay.sensor_radius)
        # a map is drawn as its image (ROS: y up); the open grid y down, as before
        origin: Literal["upper", "lower"] = "upper" if plan is None else "lower"
        extent = (-0.5, w - 0.5, h - 0.5, -0.5) if plan is None else (-0.5, w - 0.5, -0.5, h - 0.5)
        if self.walls is not None:
            cmap = cmap.with_extremes(bad=WALL_COLOUR)  # masked cells = walls
        self.im = animated(
            ax.imshow(
                self._masked(occ0 if occ0 is not None else np.full((h, w), prior)),
                cmap=cmap,
                norm=LogNorm(P_MIN, 1.0, clip=True),
                origin=origin,
                extent=extent,
                interpolation="nearest",
            )
        )
        self.view = None
        if self.vis is not None:
            self.view = animated(
                ax.imshow(
                    np.zeros((h, w, 4)),
                    origin=origin,
                    extent=extent,
                    interpolation="nearest",
                )
            )
        ax.set_xticks(range(0, w, 5 if w > 12 else 2))
        ax.set_yticks(range(0, h, 5 if h > 12 else 2))
        ax.tick_params(labelsize=7, length=2)
        rad = replay.sensor_radius
        self.fov = animated(
            ax.add_patch(
                Rectangle(
                    (0, 0),
                    2 * rad + 1,
                    2 * rad + 1,
                    fc=(0.11, 0.31, 0.85, 0.10),
                    ec="#1d4ed8",
                    lw=1.5,
                    ls="--",
                )
            )
        )
        self.det = [
            animated(
                ax.add_patch(
                    Rectangle((0, 0), 0.84, 0.84, fill=False, ec="#111827", lw=1.5, visible=False)
                )
            )
            for _ in range((2 * rad + 1) ** 2)
        ]
        (self.old_trail,) = ax.plot([], [], "-", color="#1d4ed8", lw=2, alpha=0.25)
        (self.trail,) = ax.plot([], [], "-", color="#1d4ed8", lw=2)
        animated(self.old_trail)
        (self.path,) = ax.plot([], [], "--o", color="#047857", lw=2, ms=3)
        animated(self.trail)
        animated(self.path)
        self.rings: dict[tuple[int, int], tuple[Any, Any]] = {}
        for (x, y), name in self.label.items():
            (ring,) = ax.plot(x, y, "o", ms=13, mfc="none", mew=2, visible=False)
            txt = ax.text(
                x,
                y + 0.62,
                name,
                fontsize=7,
                ha="center",
                va="center",
                weight="bold",
                visible=False,
                bbox={"fc": "white", "ec": "none", "pad": 0.3, "alpha": 0.8},
            )
            self.rings[(x, y)] = (animated(ring), animated(txt))
        (self.robot,) = ax.plot([], [], "o", color="#1d4ed8", mec="white", mew=1.5, ms=9)
        animated(self.robot)

        # -- latest VLM image, its answer, the plan -------------------------------------------
        ax_img = fig.add_axes((0.535, 0.60, 0.13, 0.23))
        ax_img.set_xticks([])
        ax_img.set_yticks([])
        side = int(replay.preset.get("world", {}).get("image_size", 64))
        self.blank = np.full((side, side, 3), 235, np.uint8)
        self.img = animated(ax_img.imshow(self.blank, interpolation="nearest"))
        self.t_img_title = animated(fig.text(0.535, 0.855, "", fontsize=8, va="bottom"))
        self.t_answer = animated(
            fig.text(0.535, 0.585, "", fontsize=7.5, va="top", family="monospace")
        )
        self.t_plan = animated(fig.text(0.535, 0.455, "", fontsize=8, va="top"))

        # -- posterior: one fixed row per candidate the episode discovers, then ∅ -------------
        ax_p = fig.add_axes((0.80, 0.50, 0.14, 0.35))
        names = [*self.label.values(), "∅"]
        ys = np.arange(len(names))[::-1]
        self.bars = [animated(b) for b in ax_p.barh(ys, np.zeros(len(names)), height=0.7)]
        self.bars[-1].set_color("#cbd5e1")
        self.bar_txt = [animated(ax_p.text(0.02, y, "", va="center", fontsize=6.5)) for y in ys]
        ax_p.axvline(replay.eta, color="#b91c1c", ls="--", lw=1)
        ax_p.set_yticks(ys, names, fontsize=7)
        ax_p.set_xlim(0, 1)
        ax_p.set_ylim(-0.6, max(len(names), 4) - 0.4)
        ax_p.tick_params(axis="x", labelsize=6.5)
        ax_p.set_title("identity posterior π\n(∅: not found yet)", fontsize=8, pad=2)

        # -- entropies over time ------------------------------------------------------------
        ax_e = fig.add_axes((0.58, 0.07, 0.36, 0.21))
        hsem = [rec.H_sem for rec in s]
        ax_e.plot([rec.H_sp for rec in s], color="#2563eb", lw=1.5, label="H_sp (spatial)")
        ax_e.set_ylabel("H_sp bits", fontsize=7, color="#2563eb")
        ax_e.tick_params(labelsize=7)
        ax_e.set_xlim(0, max(self.T, 1))
        ax_e.set_xlabel("step", fontsize=7, labelpad=1)
        ax2 = ax_e.twinx()
        ax2.plot(hsem, color="#d97706", lw=1.5, label="H_sem (semantic)")
        ax2.set_ylabel("H_sem bits", fontsize=7, color="#d97706")
        ax2.tick_params(labelsize=7)
        ax2.set_ylim(0, max(max(hsem), 1e-6) * 1.05)
        ax_e.set_title("uncertainty over time", fontsize=8, pad=2)
        if self.confident is not None:
            ax_e.axvline(self.confident, color="#b91c1c", ls=":", lw=1.2)
            ax_e.text(
                self.confident,
                ax_e.get_ylim()[1],
                f"max π ≥ η at step {self.confident} ",
                fontsize=6.5,
                color="#b91c1c",
                va="top",
                ha="right",
            )
        lines = ax_e.get_lines()[:1] + ax2.get_lines()[:1]
        ax_e.legend(lines, [str(x.get_label()) for x in lines], fontsize=6.5, loc="center left")
        self.cursor = animated(ax_e.axvline(0, color="#111827", lw=1))

        self.anim = anim
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)

    def _masked(self, occ: np.ndarray) -> np.ndarray:
        """The occupancy image with the walls masked (drawn `WALL_COLOUR`) on a map."""
        return occ if self.walls is None else np.ma.masked_array(occ, mask=self.walls)

    def draw(self, t: int) -> np.ndarray:
        r, rec = self.r, self.r.steps[t]
        occ = r.occupancy(t)
        if occ is not None:
            self.im.set_data(self._masked(occ))
        pos = rec.position
        if self.view is not None and self.vis is not None:
            rgba = np.zeros((*r.shape[::-1], 4))
            seen = self.vis.cells(pos)
            rgba[seen[:, 1], seen[:, 0]] = _VIEW_RGBA
            self.view.set_data(rgba)
        cut = max(0, t - _RECENT)  # older moves faded, as in the HTML viewer
        self.old_trail.set_data(
            [s.position[0] for s in r.steps[: cut + 1]],
            [s.position[1] for s in r.steps[: cut + 1]],
        )
        self.trail.set_data(
            [s.position[0] for s in r.steps[cut : t + 1]],
            [s.position[1] for s in r.steps[cut : t + 1]],
        )
        self.robot.set_data([pos[0]], [pos[1]])
        rad = r.sensor_radius
        self.fov.set_xy((pos[0] - rad - 0.5, pos[1] - rad - 0.5))
        path: tuple[tuple[int, int], ...] = rec.path or ()
        self.path.set_data([pos[0]] + [c[0] for c in path], [pos[1]] + [c[1] for c in path])
        dets: tuple[tuple[int, int], ...] = rec.detections or ()
        for i, sq in enumerate(self.det):
            sq.set_visible(i < len(dets))
            if i < len(dets):
                sq.set_xy((dets[i][0] - 0.42, dets[i][1] - 0.42))
        top = rec.posterior.top()
        pis = dict(rec.posterior.candidates)
        for cell, (ring, txt) in self.rings.items():
            on = cell in pis
            ring.set_visible(on)
            txt.set_visible(on)
            if on:
                is_top = top is not None and top[0] == cell
                col = ("#ca8a04" if pis[cell] >= r.eta else "#047857") if is_top else "#475569"
                ring.set_markeredgecolor(col)
                ring.set_markeredgewidth(3 if is_top else 2)
        for i, cell in enumerate(self.label):
            self._bar(i, pis.get(cell), top is not None and pis.get(cell) == top[1])
        self._bar(len(self.label), rec.posterior.undiscovered, False)
        self.t_status.set_text(
            f"step {t}/{self.T} · robot at ({pos[0]}, {pos[1]}) · "
            f"{len(rec.posterior.candidates)}/{r.n_total} "
            f"candidates found · max π = {self.max_pi[t]:.3f}"
        )
        self._query_panel(t)
        self._plan_panel(rec, top)
        if self.pano is not None:
            self._panorama(t)
        self.cursor.set_xdata([t, t])

        canvas = self.canvas
        canvas.restore_region(self.background)
        for a in self.anim:
            (a.axes or self.fig).draw_artist(a)
        return np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3])

    def _panorama(self, t: int) -> None:
        """Step t's panorama (the views side by side) and its detection boxes (3D only)."""
        from vlmsearch.records import TraceError

        fp = self.fp[t]
        rgb = None
        if fp is not None:
            try:
                rgb = fp.rgb()
            except TraceError:
                rgb = None
        assert self.pano is not None
        if rgb is None or fp is None:
            self.pano.set_data(np.full(self.pano.get_array().shape, 235, np.uint8))
            boxes: tuple[Any, ...] = ()
        else:
            self.pano.set_data(np.concatenate(list(rgb), axis=1))
            boxes = fp.boxes
        for i, patch in enumerate(self.pano_boxes):
            patch.set_visible(i < len(boxes))
            if i < len(boxes) and fp is not None:
                view, (x0, y0, x1, y1), _, _ = boxes[i]
                patch.set_xy((view * fp.width + x0 - 0.5, y0 - 0.5))
                patch.set_width(x1 - x0)
                patch.set_height(y1 - y0)

    def _bar(self, i: int, value: float | None, is_top: bool) -> None:
        bar, txt = self.bars[i], self.bar_txt[i]
        bar.set_width(value or 0.0)
        if i < len(self.label):
            bar.set_color("#047857" if is_top else "#94a3b8")
        txt.set_x(min(value or 0.0, 0.78) + 0.02)
        if value is None:
            txt.set_text("")
        else:
            txt.set_text(f"{value:.2f}" if value >= 0.005 or value == 0 else f"{value:.0e}")

    def _query_panel(self, t: int) -> None:
        st = self.last_query[t]
        if st < 0:
            self.img.set_data(self.blank)
            self.t_img_title.set_text("no VLM query yet")
            self.t_answer.set_text("")
            return
        k = len(self.r.steps[st].queries) - 1
        q = self.r.steps[st].queries[k]
        img = self.images.get(st, k)
        self.img.set_data(img if img is not None and img.shape == self.blank.shape else self.blank)
        cell = q.cell
        when = "this step" if st == t else f"step {st}"
        self.t_img_title.set_text(
            f"VLM query ({when}): {self.label.get(cell, 'object')} ({cell[0]}, {cell[1]})\n"
            f"blur {100 * (q.blur or 0.0):.0f}%, quality {q.quality or 0.0:.2f}"
        )
        if q.error or not q.distributions:
            self.t_answer.set_text("answer rejected:\nnothing fused")
            return
        lines = ["VLM answer: top value, p, weight"]
        want = self.r.description
        for a, vals in self.r.vocabulary.items():
            p = q.distributions.get(a)
            if p is None:
                continue
            j = int(np.argmax(p))
            mark = "✓" if vals[j] in want.get(a, "").split("|") else ("✗" if a in want else " ")
            w = (q.weights or {}).get(a)
            ws = f" w={w:.2f}" if w is not None else ""
            lines.append(f"{a:<8}{vals[j]:<13}{p[j]:.2f}{ws} {mark}")
        self.t_answer.set_text("\n".join(lines))

    def _plan_panel(self, rec: StepRecord, top: tuple[tuple[int, int], float] | None) -> None:
        if rec.path is None and rec.move is None:
            if top is not None and top[1] >= self.r.eta:
                x, y = top[0]
                txt = (
                    f"STOPPED: max π = {top[1]:.3f} ≥ η\ndeclares "
                    f"{self.label[(x, y)]} at ({x}, {y}) the target"
                )
            else:
                txt = "STOPPED at T_max without reaching η"
        elif rec.I_sp is not None and self.alpha is not None:
            a, sp = self.alpha, rec.I_sp
            b = self.beta if self.beta is not None else 0.0
            se = rec.I_sem if rec.I_sem is not None else 0.0
            share = a * sp / max(a * sp + b * se, 1e-12)
            why = "exploring" if share >= 0.5 else "identifying"
            txt = (
                f"chosen {len(rec.path or [])}-step path (green), best by\n"
                f"α·I_sp + β·I_sem = {a:g}×{sp:.2f} + {b:g}×{se:.2f}\n"
                f"  = {a * sp:.2f} + {b * se:.2f} = {rec.score:.2f} bits\n"
                f"→ {why}: {100 * max(share, 1 - share):.0f}% of the score is "
                f"{'spatial (I_sp)' if share >= 0.5 else 'semantic (I_sem)'}"
            )
        else:
            txt = f"{self.r.header.planner} planner: no information score"
        self.t_plan.set_text(txt)


def _frames(painter: _Painter, steps: list[int]) -> Iterator[np.ndarray]:
    for t in steps:
        yield painter.draw(t)


def _palette_sample(painter: _Painter, steps: list[int], images: QueryImages) -> np.ndarray:
    """Pixels to build the GIF palette from: first and last frames plus every query image
    (the images' blurred colours appear in no single frame)."""
    first, last = painter.draw(steps[0]), painter.draw(steps[-1])
    width = first.shape[1]
    tiles = [im for _, im in sorted(images.images.items())]
    rows = [first, last]
    if tiles:
        side = tiles[0].shape[0]
        per_row = max(1, width // side)
        for i in range(0, len(tiles), per_row):
            row = np.full((side, width, 3), 255, np.uint8)
            for j, im in enumerate(tiles[i : i + per_row]):
                if im.shape == (side, side, 3):
                    row[:, j * side : (j + 1) * side] = im
            rows.append(row)
    return np.concatenate(rows, axis=0)


def _write_gif(frames: Iterator[np.ndarray], path: Path, fps: float, sample: np.ndarray) -> None:
    from PIL import Image

    # One palette for every frame keeps colours stable and lets Pillow encode each
    # frame as the small rectangle that changed.
    pal = Image.fromarray(sample).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    palette = pal.getpalette()

    def indexed(rgb: np.ndarray) -> Image.Image:
        idx = np.asarray(Image.fromarray(rgb).quantize(palette=pal, dither=Image.Dither.NONE))
        im = Image.fromarray(idx)  # mode L; putpalette makes it P
        im.putpalette(palette or [])
        return im

    images = [indexed(f) for f in frames]
    ms = max(20, round(1000 / fps))
    durations = [ms] * (len(images) - 1) + [max(ms, _HOLD_LAST_MS)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=durations, loop=0)


def _write_mp4(frames: Iterator[np.ndarray], path: Path, fps: float) -> None:
    try:
        import av
    except ImportError:
        raise ReplayError(
            "MP4 output needs the optional PyAV package, the video extra "
            "(pip install 'vlmsearch[video]'); use --gif instead"
        ) from None
    from fractions import Fraction

    rate = Fraction(fps).limit_denominator(1000)
    with av.open(str(path), mode="w") as container:
        try:
            stream = container.add_stream("libx264", rate=rate)
        except Exception:  # a PyAV build without x264: FFmpeg's own MPEG-4 Part 2 encoder
            stream = container.add_stream("mpeg4", rate=rate)
        stream.pix_fmt = "yuv420p"
        for i, f in enumerate(frames):
            if i == 0:
                stream.height, stream.width = f.shape[:2]
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def write_animation(
    replay: Replay,
    path: Path | str,
    *,
    stride: int | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
    fps: float = 5.0,
    images: QueryImages | None = None,
) -> Path:
    """Write the replay as ``.gif`` (Pillow) or ``.mp4`` (needs PyAV); returns the path.

    Frames are the steps `frame_steps` picks; `fps` sets the playback rate.
    """
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ReplayError(
            f"{out}: an animation ends in {' or '.join(ANIMATION_SUFFIXES)} "
            f"(got {suffix or 'none'!r})"
        )
    if not (0 < fps <= 60):
        raise ReplayError(f"fps must be in (0, 60], got {fps}")
    steps = frame_steps(len(replay.steps), stride=stride, max_frames=max_frames)
    imgs = images if images is not None else query_images(replay)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReplayError(f"cannot write {out}: {exc}") from None
    tmp = out.with_name(out.name + ".tmp" + suffix)
    painter = _Painter(replay, imgs)
    try:
        if suffix == ".gif":
            sample = _palette_sample(painter, steps, imgs)
            _write_gif(_frames(painter, steps), tmp, fps, sample)
        else:
            _write_mp4(_frames(painter, steps), tmp, fps)
        tmp.replace(out)
    except OSError as exc:
        raise ReplayError(f"cannot write {out}: {exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return out
