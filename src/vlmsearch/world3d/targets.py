"""Seeded first-person crops of candidate objects: the 3D world's study targets.

`render_crops` places random candidates (kind x colour, cycling through every combination in
shuffled order) in an open room, puts the robot at random free cells, renders the panorama,
runs the detector model and crops every detection of a candidate within `max_range` — the
images the VLM sees in the 3D world (`world3d.crops`: a frame and a box, never the entity).
Each `CropView` keeps the truth (kind, colour, distance, visible share) for scoring only.
False alarms (no entity) have no truth and are left out. The embedded VLM's 3D reader
(`vlm.embedded.perception3d`) learns its prototypes from one seed of this generator; the
interface and calibration studies draw their targets from other seeds.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.errors import ConfigError
from vlmsearch.world.maps import parse_text_map
from vlmsearch.world3d.camera import CameraConfig, render_panorama
from vlmsearch.world3d.crops import detection_crop
from vlmsearch.world3d.detector import DetectorConfig, detect
from vlmsearch.world3d.scene import COLOURS, KINDS, Candidate3D, build_scene

__all__ = ["CropSetConfig", "CropView", "render_crops"]


@dataclass(frozen=True)
class CropView:
    """One crop around a detection of a candidate, and its truth (for scoring only)."""

    image: NDArray[np.uint8]
    kind: str
    colour: str
    distance_m: float
    visible_share: float


@dataclass(frozen=True)
class CropSetConfig:
    """How `render_crops` stages its scenes.

    room:        side of the open square room, in cells (1 m each).
    objects:     candidates per scene.
    stops:       robot cells rendered per scene (a panorama each).
    max_range:   metres: detections farther than this are dropped.
    image_size:  crop side in pixels.
    """

    room: int = 8
    objects: int = 5
    stops: int = 8
    max_range: float = 6.0
    image_size: int = 64

    def __post_init__(self) -> None:
        if not (isinstance(self.room, int) and 3 <= self.room <= 30):
            raise ConfigError(f"crop-set room must be 3 to 30 cells, got {self.room!r}")
        if not (self.objects >= 1 and self.objects + self.stops <= self.room * self.room):
            raise ConfigError("crop-set objects and stops must fit the room's cells")
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise ConfigError(f"crop-set max_range must be > 0 m, got {self.max_range!r}")


def _combinations(
    kinds: Sequence[str], colours: Sequence[str], rng: np.random.Generator
) -> itertools.cycle[tuple[str, str]]:
    combos = list(itertools.product(kinds, colours))
    order = rng.permutation(len(combos))
    return itertools.cycle([combos[i] for i in order])


def render_crops(
    n: int,
    kinds: Sequence[str],
    colours: Sequence[str],
    *,
    rng: np.random.Generator,
    config: CropSetConfig | None = None,
) -> list[CropView]:
    """`n` crops of candidates of `kinds` x `colours` (module doc), drawn from `rng` only.

    Per scene: `config.objects` combinations from the shuffled cycle, on distinct random
    cells with random yaws; then `config.stops` robot cells (random, free) with a random
    heading each, one panorama, the detector (no false alarms are kept) and a crop per
    detection within `max_range`, in the detector's order. Raises `ConfigError` for a kind
    or colour the 3D engine cannot show (one line) and `Engine3DError` without the engine.
    """
    config = config or CropSetConfig()
    if n < 0:
        raise ConfigError(f"the number of crops must be >= 0, got {n}")
    for value, known, what in ((kinds, KINDS, "kind"), (colours, COLOURS, "colour")):
        bad = [v for v in value if v not in known]
        if bad or not value:
            raise ConfigError(
                f"the 3D world cannot show {what} {bad[0] if bad else '(none given)'!r}; "
                f"it shows: {', '.join(known)}"
            )
    side = config.room
    plan = parse_text_map("\n".join(["." * side] * side))
    cells = [(x, y) for x in range(side) for y in range(side)]
    camera = CameraConfig()
    detector = DetectorConfig(false_alarm_rate=0.0)
    combos = _combinations(kinds, colours, rng)
    out: list[CropView] = []
    while len(out) < n:
        picks = rng.permutation(len(cells))[: config.objects + config.stops]
        spots = [cells[i] for i in picks]
        cands = [Candidate3D(c, *next(combos)) for c in spots[: config.objects]]
        with build_scene(plan, cands, rng=rng) as scene:
            for stop in spots[config.objects :]:
                pano = render_panorama(scene, stop, camera, float(rng.uniform(-math.pi, math.pi)))
                for d in detect(pano, scene.volumes, detector, rng=rng):
                    if d.entity is None or d.distance_m > config.max_range:
                        continue
                    truth = cands[d.entity]
                    image = detection_crop(pano, d.view, d.box, size=config.image_size)
                    out.append(
                        CropView(image, truth.kind, truth.colour, d.distance_m, d.visible_share)
                    )
    return out[:n]
