"""The detector model: candidates by box and share, p_d falling with distance and occlusion,
false alarms on the background, all draws from the Generator passed in."""

from __future__ import annotations

from collections.abc import Iterator
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world3d.camera import Panorama, project_volume, render_panorama
from vlmsearch.world3d.detector import DetectorConfig, detect, detection_probability
from vlmsearch.world3d.scene import Candidate3D, Scene3D, build_scene


@pytest.fixture(scope="module")
def corridor(engine: ModuleType) -> Iterator[tuple[Scene3D, Panorama]]:
    """A 16x5 grid seen from (1, 2) facing +x: balls 2 m and 10 m ahead in the open, and a
    third hidden behind the wall cell (4, 3), which lies on the line to it."""
    mask = np.ones((16, 5), dtype=bool)
    mask[4, 3] = False
    cands = [
        Candidate3D((3, 2), "ball", "red"),  # 2 m ahead
        Candidate3D((11, 1), "ball", "blue"),  # 10 m ahead, slightly to the right
        Candidate3D((7, 4), "ball", "green"),  # 6.3 m ahead, 18° left, behind the wall
    ]
    scene = build_scene(FloorPlan(mask), cands, rng=np.random.default_rng(0))
    pano = render_panorama(scene, (1, 2), heading=0.0)
    yield scene, pano
    scene.close()


def test_bad_detector_config_is_a_one_line_config_error() -> None:
    for kwargs in (
        {"min_share": 1.5},
        {"p_max": -0.1},
        {"half_distance": 0.0},
        {"false_alarm_rate": float("inf")},
        {"false_alarm_size": (0.5, 0.1)},
        {"box_noise": 2.0},
        {"samples": 1},
    ):
        with pytest.raises(ConfigError) as info:
            DetectorConfig(**kwargs)  # type: ignore[arg-type]
        assert "detector" in str(info.value) and "\n" not in str(info.value)


def test_detection_probability_falls_with_distance_and_occlusion() -> None:
    cfg = DetectorConfig(p_max=0.9, half_distance=4.0, steepness=2.0, share_exponent=1.0)
    d = np.linspace(0.0, 20.0, 41)
    p = detection_probability(d, 1.0, cfg)
    assert p[0] == pytest.approx(0.9) and np.all(np.diff(p) < 0)
    assert detection_probability(4.0, 1.0, cfg) == pytest.approx(0.45)  # half at d_half
    s = np.linspace(0.0, 1.0, 11)
    ps = detection_probability(3.0, s, cfg)
    assert ps[0] == 0.0 and np.all(np.diff(ps) > 0)
    assert detection_probability(3.0, 0.5, cfg) == pytest.approx(0.5 * float(ps[-1]))


def test_only_boxes_in_frame_with_enough_share_are_candidates(
    corridor: tuple[Scene3D, Panorama],
) -> None:
    scene, pano = corridor
    # p_max = 1 and no fall-off: every candidate detection is detected
    sure = DetectorConfig(p_max=1.0, half_distance=1e6, false_alarm_rate=0.0, box_noise=0.0)
    found = detect(pano, scene.volumes, sure, rng=np.random.default_rng(0))
    assert sorted(d.entity for d in found) == [0, 1]  # the green ball is behind the wall
    near, far = sorted(found, key=lambda d: d.distance_m)
    assert near.view == far.view == 0 and near.visible_share == 1.0
    assert near.distance_m == pytest.approx(2.0, abs=0.3) and far.distance_m > 9.5
    assert near.box == pytest.approx(project_volume(pano.views[0], scene.volumes[0]))
    # its box is in the frame (the wall is in front of it), but none of it shows
    assert project_volume(pano.views[0], scene.volumes[2]) is not None


def test_same_generator_same_detections(corridor: tuple[Scene3D, Panorama]) -> None:
    scene, pano = corridor
    cfg = DetectorConfig(false_alarm_rate=2.0)
    runs = [detect(pano, scene.volumes, cfg, rng=np.random.default_rng(s)) for s in (7, 7, 8)]
    assert runs[0] == runs[1]
    # and the draws really come from it: other seeds give other lists
    others = [detect(pano, scene.volumes, cfg, rng=np.random.default_rng(s)) for s in range(10)]
    assert len({tuple(r) for r in others}) > 5


def test_detection_falls_with_distance(corridor: tuple[Scene3D, Panorama]) -> None:
    scene, pano = corridor
    cfg = DetectorConfig(false_alarm_rate=0.0)
    rng = np.random.default_rng(11)
    n = 400
    counts = {0: 0, 1: 0}
    for _ in range(n):
        for d in detect(pano, scene.volumes, cfg, rng=rng):
            counts[d.entity] += 1  # type: ignore[index]
    sure = DetectorConfig(p_max=1.0, half_distance=1e6, false_alarm_rate=0.0)
    truth = {d.entity: d for d in detect(pano, scene.volumes, sure, rng=np.random.default_rng(0))}
    for i in (0, 1):
        p = float(detection_probability(truth[i].distance_m, truth[i].visible_share, cfg))
        sd = (p * (1 - p) / n) ** 0.5
        assert abs(counts[i] / n - p) < 4 * sd + 1e-9, (i, counts[i], p)
    assert counts[0] / n > 0.8 and counts[1] / n < 0.35  # 2 m against 10 m (d_half = 6 m)


def test_false_alarms_carry_no_entity_and_lie_on_background(
    corridor: tuple[Scene3D, Panorama],
) -> None:
    scene, pano = corridor
    cfg = DetectorConfig(p_max=0.0, false_alarm_rate=3.0)  # only false alarms
    rng = np.random.default_rng(5)
    alarms = [d for _ in range(50) for d in detect(pano, scene.volumes, cfg, rng=rng)]
    # Poisson(3) per view, 4 views, 50 panoramas: mean 600, sd ~24.5
    assert 500 < len(alarms) < 700
    assert all(a.entity is None and a.distance_m == 0.0 and a.visible_share == 0.0 for a in alarms)
    boxes = {
        k: [b for v in scene.volumes if (b := project_volume(pano.views[k], v)) is not None]
        for k in range(4)
    }
    for a in alarms:
        x0, y0, x1, y1 = a.box
        assert 0 <= x0 < x1 <= 160 and 0 <= y0 < y1 <= 120
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        for bx0, by0, bx1, by1 in boxes[a.view]:  # the centre is off every entity's box
            inside = bx0 <= cx <= bx1 and by0 <= cy <= by1
            edge = x0 == 0 or y0 == 0 or x1 == 160 or y1 == 120  # a clipped box moves its centre
            assert not inside or edge


def test_box_noise_scales_with_box_size(corridor: tuple[Scene3D, Panorama]) -> None:
    scene, pano = corridor
    true = project_volume(pano.views[0], scene.volumes[0])
    assert true is not None
    cfg = DetectorConfig(p_max=1.0, half_distance=1e6, false_alarm_rate=0.0, box_noise=0.1)
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(200):
        d = next(d for d in detect(pano, scene.volumes, cfg, rng=rng) if d.entity == 0)
        errs.append(np.subtract(d.box, true))
    errs_arr = np.array(errs)
    w, h = true[2] - true[0], true[3] - true[1]
    sd = errs_arr.std(axis=0)
    # sigma = 0.1 x width for the x edges, 0.1 x height for the y edges (clipping aside)
    assert sd[0] == pytest.approx(0.1 * w, rel=0.25) and sd[1] == pytest.approx(0.1 * h, rel=0.25)
    assert np.abs(errs_arr.mean(axis=0)).max() < 0.05 * max(w, h)
