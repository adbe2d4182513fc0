"""`World3D`: the episode's world with ``world.engine=miniworld`` — the grid's `World` API
over a first-person MiniWorld scene (docs/world3d.md, issue 29).

The scenario (candidates, target, hard distractors), the floor plan, the start, the random
streams and the moves are `world.simulator.World`'s; only the senses differ:

- **sense** (`World3D.sense`): the robot renders a panorama from its cell (view 0 facing
  +x, `engine3d.views` views of 360°/V), the detector model (`world3d.detector`, on
  simulator truth: the true volumes and the rendered depth) reports boxes, drawn from the
  sensor stream. The observed cells are the union of the views' `frustum_cells` (free, in
  line of sight, within the range), clipped to the Chebyshev footprint of
  ``sensor.radius`` (the planner's sensor model); the robot's own cell is not observed (the
  camera stands in it). A cell is *detected* when a box falls in it: a real object's box
  in its object's cell, a false alarm's where the depth at the box centre, unprojected,
  lands (dropped when that is off the plan, on a wall or not an observed cell). The object
  cells are the observed cells of the real detected objects.
- **camera** (`World3D.camera`): the crop (``world.image_size`` px square,
  `world3d.crops.crop`) of the object's box in the current panorama (the larger box when
  two views detected it). Never a clean render, never the identity. Its blur is reported
  as 0.0: a crop is as sharp as the frame; what falls with distance is the crop's source
  resolution (a far object's box has few pixels) and the detection probability.
- **view** (for replays): the crops this world took, by (cell, index). A replay does not
  rebuild the scene: the trace stores each step's panorama (JPEG, shown only), its boxes
  and the camera's crops (PNG, lossless), and the replay reads a query's image from the
  stored crops, checked against the recorded digest (`records.FirstPersonRecord`,
  `replay.images`).

Truth: the scene (true positions), the detector model and the occupancy it reports read
simulator truth, as the 2D sensor does. The crops the VLM sees and everything the agent
gets (cells, detections, crops, seeds) carry no identity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError
from vlmsearch.world.grid import Cell
from vlmsearch.world.sensor import OccupancyObservation
from vlmsearch.world.simulator import STREAMS, World
from vlmsearch.world.vocabulary import Vocabulary
from vlmsearch.world3d.camera import (
    Box2D,
    CameraConfig,
    Panorama,
    View,
    frustum_cells,
    render_panorama,
)
from vlmsearch.world3d.coords import world_to_cell
from vlmsearch.world3d.crops import crop
from vlmsearch.world3d.detector import Detection, DetectorConfig, detect
from vlmsearch.world3d.scene import COLOURS, KINDS, Candidate3D, Scene3D, SceneConfig, build_scene

__all__ = ["Frame", "World3D", "check_vocabulary_3d", "unproject"]

#: Spawn-key element under the scenario stream of the scene's own stream (the yaws).
SCENE_STREAM_KEY = 3_000_000

#: What an object is drawn as when the vocabulary has no ``kind`` (no ``color``) family.
DEFAULT_KIND, DEFAULT_COLOUR = "box", "grey"

#: The families the 3D world draws and the values it can show of each.
SHOWN = {"color": COLOURS, "kind": tuple(KINDS)}


def check_vocabulary_3d(vocabulary: Vocabulary) -> None:
    """One-line `ConfigError` unless every family of `vocabulary` is one the 3D world draws
    (``color``, ``kind``) and every value one it can show (`SHOWN`)."""
    shows = "; ".join(f"{k}: {', '.join(v)}" for k, v in SHOWN.items())
    for fam in vocabulary.families:
        if fam.name not in SHOWN:
            raise ConfigError(
                f"world.engine=miniworld cannot show the family {fam.name!r} of vocabulary "
                f"{vocabulary.name!r}; it shows {shows} (e.g. --set world.vocabulary=3d)"
            )
        bad = [v for v in fam.values if v not in SHOWN[fam.name]]
        if bad:
            raise ConfigError(
                f"world.engine=miniworld cannot show {fam.name} {', '.join(bad)} of vocabulary "
                f"{vocabulary.name!r}; it shows {shows}"
            )


@dataclass(frozen=True, eq=False)
class Frame:
    """What one `World3D.sense` saw: the panorama, the detections it reported (those kept:
    real ones in observed cells, false alarms that landed on one) and each detection's
    cell (index-aligned)."""

    panorama: Panorama
    detections: tuple[Detection, ...]
    cells: tuple[Cell, ...]


def unproject(view: View, u: float, v: float, depth: float) -> NDArray[np.float64]:
    """The world point (X, Y, Z) at pixel (u, v) of `view` whose eye-space depth is `depth`
    metres (the inverse of `camera.project_points`)."""
    tan_y = math.tan(math.radians(view.fov_y) / 2)
    x_ndc = 2.0 * u / view.width - 1.0
    y_ndc = 1.0 - 2.0 * v / view.height
    eye = np.array(
        [x_ndc * depth * tan_y * view.width / view.height, y_ndc * depth * tan_y, -depth]
    )
    m = view.view_matrix
    return np.asarray(m[:3, :3].T @ (eye - m[:3, 3]), dtype=np.float64)


def _area(box: Box2D) -> float:
    return (box[2] - box[0]) * (box[3] - box[1])


class World3D(World):
    """`World` with first-person senses in a MiniWorld scene (see the module doc)."""

    def __init__(self, preset: Preset, seed: int) -> None:
        super().__init__(preset, seed)
        check_vocabulary_3d(self.scenario.vocabulary)
        e = preset.engine3d
        self.camera_config = CameraConfig(
            views=e.views, width=e.frame_width, height=e.frame_height, cam_height=e.cam_height_m
        )
        self.detector_config = DetectorConfig(
            min_share=e.detector_min_share,
            p_max=e.detector_p_max,
            half_distance=e.detector_half_distance_m,
            steepness=e.detector_steepness,
            share_exponent=e.detector_share_exponent,
            false_alarm_rate=e.detector_false_alarm_rate,
            box_noise=e.detector_box_noise,
        )
        self.cell_size = e.cell_size_m
        self.max_range = e.max_range(preset.sensor.radius)
        cands = []
        for c in self.scenario.candidates:
            attrs = c.attribute_dict()
            kind, colour = attrs.get("kind", DEFAULT_KIND), attrs.get("color", DEFAULT_COLOUR)
            cands.append(Candidate3D(c.cell, kind, colour))
        base = self.streams[STREAMS["scenario"]]
        scene_seq = np.random.SeedSequence(
            base.entropy, spawn_key=(*base.spawn_key, SCENE_STREAM_KEY)
        )
        self.scene: Scene3D = build_scene(
            self.floor_plan,
            cands,
            SceneConfig(cell_size=e.cell_size_m, wall_height=e.wall_height_m),
            rng=np.random.default_rng(scene_seq),
        )
        self._cell_of_entity = [c.cell for c in cands]
        #: The last frame sensed at each robot cell (robots never share a cell).
        self.frames: dict[Cell, Frame] = {}
        self._current: Frame | None = None
        self._crops: dict[tuple[Cell, int], np.ndarray] = {}

    # -- the senses -------------------------------------------------------------------------

    def observed_cells(self, position: Cell, panorama: Panorama) -> NDArray[np.int64]:
        """(M, 2) cells the panorama from `position` observes (module doc), sorted (x, y)."""
        parts = [
            frustum_cells(
                self.floor_plan, position, v, cell_size=self.cell_size, max_range=self.max_range
            )
            for v in panorama.views
        ]
        cells = np.concatenate(parts) if parts else np.zeros((0, 2), dtype=np.int64)
        r = self.preset.sensor.radius
        near = np.max(np.abs(cells - np.asarray(position)), axis=1) <= r if len(cells) else []
        cells = np.unique(cells[near], axis=0).astype(np.int64)
        return cells.reshape(-1, 2)

    def _detection_cell(self, panorama: Panorama, d: Detection) -> Cell | None:
        if d.entity is not None:
            return self._cell_of_entity[d.entity]
        view = panorama.views[d.view]
        u, v = (d.box[0] + d.box[2]) / 2, (d.box[1] + d.box[3]) / 2
        row = min(int(v), view.height - 1)
        col = min(int(u), view.width - 1)
        depth = float(panorama.depth[d.view, row, col])
        if not math.isfinite(depth) or depth >= 99.0:  # MiniWorld's far plane: nothing drawn
            return None
        p = unproject(view, col + 0.5, row + 0.5, depth)
        cell = world_to_cell((float(p[0]), float(p[2])), self.floor_plan.shape, self.cell_size)
        return cell if self.floor_plan.is_free(cell) else None

    def sense(self, position: Cell) -> OccupancyObservation:
        """One first-person measurement from `position` (module doc)."""
        pos = (int(position[0]), int(position[1]))
        pano = render_panorama(self.scene, pos, self.camera_config)
        dets = detect(pano, self.scene.volumes, self.detector_config, rng=self._sensor_rng)
        cells = self.observed_cells(pos, pano)
        index = {(int(x), int(y)): i for i, (x, y) in enumerate(cells)}
        detected = np.zeros(len(cells), dtype=bool)
        kept: list[Detection] = []
        kept_cells: list[Cell] = []
        objects: set[Cell] = set()
        for d in dets:
            cell = self._detection_cell(pano, d)
            if cell is None or cell not in index:
                continue
            detected[index[cell]] = True
            kept.append(d)
            kept_cells.append(cell)
            if d.entity is not None:
                objects.add(cell)
        frame = Frame(pano, tuple(kept), tuple(kept_cells))
        self.frames[pos] = frame
        self._current = frame
        return OccupancyObservation(
            position=pos,
            cells=cells,
            detected=detected,
            object_cells=tuple(c for c in map(tuple, cells.tolist()) if c in objects),  # type: ignore[misc]
        )

    def box_of(self, cell: Cell, frame: Frame | None = None) -> tuple[int, Box2D]:
        """(view, box) of the real object at `cell` in `frame` (default: the last sensed),
        the larger box when two views detected it."""
        frame = frame or self._current
        if frame is None:
            raise ConfigError("no panorama yet: sense() before camera()")
        best: tuple[int, Box2D] | None = None
        for d, c in zip(frame.detections, frame.cells, strict=True):
            if (
                d.entity is not None
                and c == cell
                and (best is None or _area(d.box) > _area(best[1]))
            ):
                best = (d.view, d.box)
        if best is None:
            raise ConfigError(f"the object at {cell} was not detected in the last panorama")
        return best

    def camera(self, cell: Cell, distance: int = 0) -> tuple[np.ndarray, float, int, int]:
        """(crop, blur 0.0, VLM seed, view index) of the object at `cell` in the current
        panorama (module doc); `distance` is not read (the crop shows what it shows)."""
        cell = (int(cell[0]), int(cell[1]))
        view, box = self.box_of(cell)
        assert self._current is not None
        image = crop(self._current.panorama.rgb[view], box, size=self.preset.world.image_size)
        index = self._queries.get(cell, 0)
        self._queries[cell] = index + 1
        self._crops[(cell, index)] = image
        return image, 0.0, self._vlm_seed(cell, index), index

    def _vlm_seed(self, cell: Cell, index: int) -> int:
        return int(self._stream(STREAMS["vlm"], cell, index).generate_state(1)[0] & 0x7FFFFFFF)

    def view(self, cell: Cell, index: int, distance: int = 0) -> tuple[np.ndarray, float, int]:
        """(crop, 0.0, VLM seed) of view `index` of the object at `cell`, as `camera` took
        it in this world; a view not yet taken raises `ConfigError` (a crop depends on the
        robot's path: replays recrop the trace's panoramas, `replay.images`)."""
        key = ((int(cell[0]), int(cell[1])), int(index))
        if key not in self._crops:
            raise ConfigError(
                f"view {index} of the object at {key[0]} was not taken in this 3D world"
            )
        return self._crops[key], 0.0, self._vlm_seed(*key)

    @property
    def frame(self) -> Frame | None:
        """The last sensed frame (any robot)."""
        return self._current

    def close(self) -> None:
        self.scene.close()
