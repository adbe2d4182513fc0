"""The self-contained HTML replay viewer: one file, inline CSS/JS/data, no network.

The page (template `viewer.html` beside this module) embeds two JSON blocks: ``replay-data``
— what the agent saw and did (the trace steps, with each query's re-rendered image as a
PNG data URL) — and ``replay-truth`` — the scenario and result, shown only behind the
"show ground truth" toggle. On a map (the trace header's ``map``) the data also holds the
floor plan (``meta.map``: its bit-packed free cells) and each step's cells in view
(``steps[t].view``, line of sight from `world.visibility`): the page draws walls dark and
shades the cells the sensor actually saw; on the open grid neither key exists and the page
draws what it drew before. The viewer reads ``#step=N`` (and ``&truth=1``) from the URL
and mirrors its state in the DOM (``body[data-step]``, ``body[data-frame]``,
``#posterior [data-cell][data-pi]``) so a headless browser can check it.
"""

from __future__ import annotations

import html
import json
import math
import re
from importlib import resources
from pathlib import Path
from typing import Any

from vlmsearch.replay.images import QueryImages, png_data_url, query_images
from vlmsearch.replay.trace import Replay, ReplayError
from vlmsearch.world.visibility import visibility

__all__ = [
    "colormap",
    "fill_template",
    "script_json",
    "viewer_payload",
]

HTML_SUFFIXES = (".html", ".htm")

#: Lower end of the occupancy colour scale (log10): cells below this look fully explored.
P_MIN = 1e-3


def colormap(prior: float) -> dict[str, Any]:
    """Occupancy colours on a log scale from `P_MIN` to 1, anchored at the prior.

    White = looked at and empty, light blue = still at the prior N/N_g (unexplored),
    orange to dark red = something is probably there. Shared by the HTML and the GIF.
    """
    lo = math.log10(P_MIN)

    def t(p: float) -> float:
        return min(1.0, max(0.0, (math.log10(max(p, P_MIN)) - lo) / -lo))

    tp = t(prior)
    stops = [
        (0.0, "#ffffff"),
        (tp, "#bfd3ea"),
        (tp + 0.45 * (1 - tp), "#fdae6b"),
        (tp + 0.8 * (1 - tp), "#e6550d"),
        (1.0, "#7f0000"),
    ]
    ticks = [(P_MIN, f"{P_MIN:g}"), (prior, f"prior {prior:.3g}"), (0.5, "0.5"), (1.0, "1")]
    if t(0.1) - tp > 0.12:
        ticks.insert(2, (0.1, "0.1"))
    return {"p_min": P_MIN, "stops": [[round(a, 4), c] for a, c in stops], "ticks": ticks}


def _finite(x: Any) -> Any:
    """JSON-safe copy: non-finite floats become None (the page uses strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def viewer_payload(
    replay: Replay, images: QueryImages | None = None
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """(data, truth): the two JSON blocks of the page. `truth` is None without ground truth."""
    head = replay.header
    preset = replay.preset
    params = replay.planner_params
    w, h = replay.shape
    urls: list[str] = []
    steps = []
    for t, rec in enumerate(replay.steps):
        step = rec.to_dict()
        qs = []
        for k, q in enumerate(step["queries"]):
            img = images.get(t, k) if images is not None else None
            if img is not None:
                urls.append(png_data_url(img))
            qs.append({**q, "img": len(urls) - 1 if img is not None else None})
        step["queries"] = qs
        steps.append(step)
    search = preset.get("search", {})
    sensor = preset.get("sensor", {})
    n_total = replay.n_total
    config = {k: v for k, v in head.to_dict().items() if k not in ("scenario", "result")}
    plan = replay.floor_plan
    if plan is not None:  # the free-cell bits go in meta.map, not in the text dump
        config["map"] = {k: v for k, v in config["map"].items() if k != "free"}
        vis = visibility(plan, replay.sensor_radius)
        for rec, step in zip(replay.steps, steps, strict=True):
            step["view"] = vis.cells(rec.position).tolist()
    notes = images.note if images is not None else "images not embedded (--no-images)"
    if images is not None and images.n_queries == 0:
        notes = None
    meta = {
        "version": replay.version,
        "source": replay.source,
        "seed": head.seed,
        "preset": preset.get("name", ""),
        "planner": head.planner,
        "alpha": params.get("alpha"),
        "beta": params.get("beta"),
        "horizon": params.get("horizon", search.get("horizon")),
        "interface": head.interface,
        "observation_model": head.observation_model,
        "shape": [w, h],
        "radius": replay.sensor_radius,
        "eta": replay.eta,
        "t_max": search.get("t_max"),
        "n_total": n_total,
        "p_detect": sensor.get("p_detect"),
        "p_false_alarm": sensor.get("p_false_alarm"),
        "description": replay.description,
        "description_text": replay.description_text,
        "vocabulary": replay.vocabulary,
        "has_occupancy": replay.steps[0].occupancy is not None,
        "images_note": notes,
        "colormap": colormap(n_total / (w * h) if n_total else 0.01),
        "config": config,
    }
    if plan is not None and head.map is not None:
        meta["map"] = {
            "name": plan.name,
            "free": head.map["free"],
            "n_free": plan.n_free,
            "resolution": plan.resolution,
        }
    data = {"meta": meta, "steps": steps, "images": urls}
    truth = None
    if replay.ground_truth is not None:
        truth = {"scenario": replay.ground_truth, "result": replay.result}
    return _finite(data), _finite(truth)


def script_json(obj: Any) -> str:
    """JSON for a ``<script type="application/json">`` block: every "<" escaped, so no
    "</script>" or "<!--" in the data can end or change the block; still valid JSON."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


def fill_template(template: str, fills: dict[str, str]) -> str:
    """Replace every placeholder of `fills` in ONE pass: a value that happens to contain
    another placeholder's name is never filled again (successive `.replace` calls would)."""
    pattern = "|".join(re.escape(k) for k in fills)
    return re.sub(pattern, lambda m: fills[m.group(0)], template)


#: The 3D episode's first-person card: the step's panorama with the detector's boxes.
PANORAMA_CARD = """
    <div class="card wide" id="panoramaCard">
      <h2>First-person panorama: what the robot's camera saw, with the detector's boxes</h2>
      <div id="panorama"></div>
    </div>"""

#: Its script: an SVG of the panorama JPEG (base64 checked by `records.FirstPersonRecord`)
#: and one rectangle per box; with ground truth shown, false alarms are drawn red.
PANORAMA_SCRIPT = """
  function panoramaNodes(t) {
    const fp = S[t].first_person;
    if (!fp) return h("div", {class: "note"}, "no panorama at this step");
    const PW = fp.width * fp.views, PH = fp.height;
    const truth = document.body.classList.contains("truth");
    const kids = [sv("image", {href: "data:image/jpeg;base64," + fp.jpeg, x: 0, y: 0,
                               width: PW, height: PH, preserveAspectRatio: "none"})];
    for (let k = 1; k < fp.views; k++)
      kids.push(sv("line", {x1: k * fp.width, x2: k * fp.width, y1: 0, y2: PH,
                            stroke: "white", "stroke-width": 1, "stroke-dasharray": "3 3"}));
    for (const b of fp.boxes) {
      const [x0, y0, x1, y1] = b.box, fa = truth && !b.object;
      kids.push(sv("rect", {x: b.view * fp.width + x0, y: y0, width: x1 - x0, height: y1 - y0,
                            fill: "none", stroke: fa ? "#dc2626" : "#facc15", "stroke-width": 1.5,
                            "stroke-dasharray": fa ? "4 2" : null},
                   sv("title", {}, "view " + b.view + ", cell " + cellTxt(b.cell))));
    }
    const svg = sv("svg", {viewBox: "0 0 " + PW + " " + PH, width: "100%",
                           "data-boxes": fp.boxes.length}, kids);
    return [svg, h("div", {class: "note"}, fp.views + " views of " + (360 / fp.views) +
      "°, view 0 facing +x, counter-clockwise; " + fp.boxes.length + " detection box(es)" +
      (truth ? " (red dashed: false alarms)" : ""))];
  }"""


def render_html(replay: Replay, *, images: bool = True, rendered: QueryImages | None = None) -> str:
    """The viewer page for `replay` as a string.

    Query images are re-rendered (`query_images`) unless `images` is False or already
    `rendered`.
    """
    if images and rendered is None:
        rendered = query_images(replay)
    data, truth = viewer_payload(replay, rendered if images else None)
    template = resources.files("vlmsearch.replay").joinpath("viewer.html").read_text("utf-8")
    meta = data["meta"]
    title = f"vlmsearch replay — {meta['preset']} seed {meta['seed']}, {meta['planner']}"
    three_d = any(rec.first_person is not None for rec in replay.steps)
    fills = {
        "__REPLAY_TITLE__": html.escape(title),
        "__REPLAY_DATA__": script_json(data),
        "__REPLAY_TRUTH__": script_json(truth),
        # a 3D episode's panorama card; the grid's page is the page of before, byte for byte
        "__REPLAY_3D_CARD__": PANORAMA_CARD if three_d else "",
        "__REPLAY_3D_SCRIPT__": PANORAMA_SCRIPT if three_d else "",
        "__REPLAY_3D_SHOW__": '\n    put("panorama", panoramaNodes(cur));' if three_d else "",
    }
    return fill_template(template, fills)


def write_html(
    replay: Replay,
    path: Path | str,
    *,
    images: bool = True,
    rendered: QueryImages | None = None,
) -> Path:
    """Write the viewer page to `path` (``.html``), atomically; returns the path."""
    out = Path(path)
    if out.suffix.lower() not in HTML_SUFFIXES:
        got = out.suffix or "none"
        raise ReplayError(f"{out}: the replay page must end in .html (got {got!r})")
    text = render_html(replay, images=images, rendered=rendered)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    except OSError as exc:
        raise ReplayError(f"cannot write {out}: {exc}") from None
    return out
