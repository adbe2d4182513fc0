"""An object detector model for the 3D world's panoramas — on simulator truth.

Like the 2D occupancy sensor (`world.sensor`), it is a *model* of a detector, not one: it
reads the true bounding volumes of the candidates (`Scene3D.volumes`) and the rendered
depth, and decides with explicit randomness what a detector would report. What it returns
carries the entity's index for evaluation only; the agent and the VLM get boxes and crops,
never identities (`world3d.crops` reads the box alone).

**Model** (one view; parameters in `DetectorConfig`):

- an entity is a *candidate detection* when its clipped pixel box is non-empty
  (`camera.project_volume`) and its visible share s (`camera.visible_share`) is
  >= ``min_share``;
- it is detected with probability

      p_d(d, s) = p_max · 1 / (1 + (d / d_half)^k) · s^γ

  d the distance from the eye to the centre of its volume (metres): p_d falls with distance
  (half of p_max·s^γ at ``d_half``, steeper for larger ``steepness`` k) and with occlusion
  (``share_exponent`` γ);
- a detected box is the true one with each edge moved by Normal(0, σ) noise,
  σ = ``box_noise`` × the box's width (x edges) or height (y edges), then clipped to the frame;
- false alarms: Poisson(``false_alarm_rate``) per view, each a box whose centre is a
  uniformly drawn background pixel (outside every entity's true box) and whose side is
  uniform in ``false_alarm_size`` × the frame height; its entity is None.

Draw order, for the same result from the same Generator: per view, the entities in index
order (one uniform each candidate, then four normals if detected), then the false alarms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.world3d.camera import Box2D, Panorama, project_volume, visible_share
from vlmsearch.world3d.volume import Volume

__all__ = ["Detection", "DetectorConfig", "detect", "detection_probability"]


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the detector model (see the module doc for the formula).

    min_share:         visible share an entity needs to be a candidate detection.
    p_max:             detection probability of a fully visible entity at distance 0.
    half_distance:     d_half, metres.
    steepness:         k of the distance fall-off.
    share_exponent:    γ of the occlusion fall-off.
    false_alarm_rate:  λ, expected false alarms per view.
    false_alarm_size:  (min, max) side of a false-alarm box, fractions of the frame height.
    box_noise:         σ of each box edge, a fraction of the box's width or height.
    samples:           per-axis lattice points for the visible share (samples³ per entity).
    """

    min_share: float = 0.3
    p_max: float = 0.95
    half_distance: float = 6.0
    steepness: float = 3.0
    share_exponent: float = 1.0
    false_alarm_rate: float = 0.1
    false_alarm_size: tuple[float, float] = (0.08, 0.3)
    box_noise: float = 0.05
    samples: int = 5

    def __post_init__(self) -> None:
        checks = (
            ("min_share", 0.0 <= self.min_share <= 1.0, "in [0, 1]"),
            ("p_max", 0.0 <= self.p_max <= 1.0, "in [0, 1]"),
            ("half_distance", self.half_distance > 0, "positive (metres)"),
            ("steepness", self.steepness > 0, "positive"),
            ("share_exponent", self.share_exponent >= 0, ">= 0"),
            ("false_alarm_rate", 0 <= self.false_alarm_rate <= 100, "in [0, 100] per view"),
            ("box_noise", 0 <= self.box_noise <= 1, "in [0, 1]"),
        )
        for name, ok, what in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ConfigError(f"detector {name} must be {what}, got {value!r}")
        lo, hi = self.false_alarm_size
        if not (0 < lo <= hi <= 1):
            raise ConfigError(
                f"detector false_alarm_size must be 0 < min <= max <= 1, got {(lo, hi)!r}"
            )
        if not (isinstance(self.samples, int) and 2 <= self.samples <= 16):
            raise ConfigError(f"detector samples must be an integer 2-16, got {self.samples!r}")


@dataclass(frozen=True)
class Detection:
    """One reported box: its `view` of the panorama, pixel `box` (x0, y0, x1, y1), the
    entity index it came from (None for a false alarm: evaluation only, never shown to the
    agent or the VLM), `distance_m` and `visible_share` (0 for a false alarm)."""

    view: int
    box: Box2D
    entity: int | None
    distance_m: float
    visible_share: float


def detection_probability(
    distance: NDArray[np.float64] | float,
    share: NDArray[np.float64] | float,
    config: DetectorConfig,
) -> NDArray[np.float64]:
    """p_d(d, s) = p_max · 1/(1 + (d/d_half)^k) · s^γ (module doc), elementwise."""
    d = np.asarray(distance, dtype=np.float64)
    s = np.clip(np.asarray(share, dtype=np.float64), 0.0, 1.0)
    fall = 1.0 / (1.0 + (d / config.half_distance) ** config.steepness)
    return config.p_max * fall * s**config.share_exponent


def _jitter(box: Box2D, sigma: float, w: int, h: int, rng: np.random.Generator) -> Box2D:
    x0, y0, x1, y1 = box
    dx0, dy0, dx1, dy1 = rng.normal(0.0, 1.0, size=4) * sigma
    bw, bh = x1 - x0, y1 - y0
    nx0, nx1 = sorted((x0 + dx0 * bw, x1 + dx1 * bw))
    ny0, ny1 = sorted((y0 + dy0 * bh, y1 + dy1 * bh))
    nx0, nx1 = min(max(nx0, 0.0), w - 1.0), min(max(nx1, 1.0), float(w))
    ny0, ny1 = min(max(ny0, 0.0), h - 1.0), min(max(ny1, 1.0), float(h))
    # at least one pixel wide and tall, so a crop always has content
    return (float(nx0), float(ny0), float(max(nx1, nx0 + 1.0)), float(max(ny1, ny0 + 1.0)))


def _false_alarms(
    view: int,
    boxes: Sequence[Box2D],
    w: int,
    h: int,
    config: DetectorConfig,
    rng: np.random.Generator,
) -> list[Detection]:
    n = int(rng.poisson(config.false_alarm_rate))
    if n == 0:
        return []
    background = np.ones((h, w), dtype=bool)
    for x0, y0, x1, y1 in boxes:
        background[int(y0) : math.ceil(y1), int(x0) : math.ceil(x1)] = False
    free = np.flatnonzero(background)
    out: list[Detection] = []
    lo, hi = config.false_alarm_size
    for _ in range(n):
        if len(free) == 0:  # entities fill the frame: nowhere for a false alarm
            break
        pix = int(free[rng.integers(len(free))])
        cy, cx = divmod(pix, w)
        side = float(rng.uniform(lo, hi)) * h
        box = (
            max(cx + 0.5 - side / 2, 0.0),
            max(cy + 0.5 - side / 2, 0.0),
            min(cx + 0.5 + side / 2, float(w)),
            min(cy + 0.5 + side / 2, float(h)),
        )
        out.append(Detection(view, box, None, 0.0, 0.0))
    return out


def detect(
    panorama: Panorama,
    volumes: Sequence[Volume],
    config: DetectorConfig | None = None,
    *,
    rng: np.random.Generator,
) -> list[Detection]:
    """What the detector model reports in every view of `panorama` (module doc), view by
    view; `volumes` are the true bounding volumes of the entities (`Scene3D.volumes`)."""
    config = config or DetectorConfig()
    out: list[Detection] = []
    for k, view in enumerate(panorama.views):
        depth = panorama.depth[k]
        boxes: list[Box2D] = []
        for i, vol in enumerate(volumes):
            box = project_volume(view, vol)
            if box is None:
                continue
            boxes.append(box)
            share = visible_share(view, vol, depth, config.samples)
            if share < config.min_share:
                continue
            dist = float(np.linalg.norm(vol.centre - view.eye))
            p = float(detection_probability(dist, share, config))
            if rng.random() < p:
                jittered = _jitter(box, config.box_noise, view.width, view.height, rng)
                out.append(Detection(k, jittered, i, dist, share))
        out.extend(_false_alarms(k, boxes, view.width, view.height, config, rng))
    return out
