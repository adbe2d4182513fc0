"""Crops around detection boxes: square, the VLM's size, inside the frame, box alone."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.world3d.camera import project_volume, render_panorama
from vlmsearch.world3d.crops import crop, crop_square, detection_crop
from vlmsearch.world3d.scene import Scene3D


def test_the_window_is_a_square_around_the_box_inside_the_frame() -> None:
    assert crop_square((70.0, 50.0, 90.0, 60.0), 160, 120, 0.25) == (65, 40, 95, 70)
    # near the left edge it is shifted right, not padded
    assert crop_square((0.0, 50.0, 10.0, 60.0), 160, 120, 0.5) == (0, 45, 20, 65)
    # larger than the frame's short side: capped at it
    assert crop_square((0.0, 0.0, 160.0, 30.0), 160, 120, 0.25) == (20, 0, 140, 120)
    # a sub-pixel box still gives a window
    x0, y0, x1, y1 = crop_square((159.6, 119.6, 159.9, 119.9), 160, 120, 0.25)
    assert x1 - x0 == y1 - y0 >= 1 and x1 <= 160 and y1 <= 120


def test_crop_is_the_vlm_image_size_and_shows_the_object(open_scene: Scene3D) -> None:
    pano = render_panorama(open_scene, (4, 5), heading=0.0)  # the red box at (7, 5) ahead
    box = project_volume(pano.views[0], open_scene.volumes[0])
    assert box is not None
    for size in (32, 64, 96):
        out = detection_crop(pano, 0, box, size=size)
        assert out.shape == (size, size, 3) and out.dtype == np.uint8
    img = crop(pano.rgb[0], box, size=64, margin=0.1).astype(int)
    red = (img[..., 0] > 90) & (img[..., 1] < 40) & (img[..., 2] < 40)
    assert red.mean() > 0.3  # the object fills the middle of its crop
    elsewhere = crop(pano.rgb[0], (0.0, 0.0, 20.0, 20.0), size=64).astype(int)
    assert ((elsewhere[..., 0] > 90) & (elsewhere[..., 1] < 40)).mean() == 0.0


def test_crops_never_see_which_entity_a_box_came_from() -> None:
    for fn in (crop, crop_square, detection_crop):
        params = set(inspect.signature(fn).parameters)
        assert not params & {"entity", "detection", "volume", "volumes", "scene"}


@pytest.mark.parametrize(("size", "margin"), [(4, 0.2), (2000, 0.2), (64, -0.1), (64, 5.0)])
def test_bad_crop_arguments_are_config_errors(size: int, margin: float) -> None:
    frame = np.zeros((120, 160, 3), dtype=np.uint8)
    with pytest.raises(ConfigError) as info:
        crop(frame, (10.0, 10.0, 20.0, 20.0), size=size, margin=margin)
    assert "\n" not in str(info.value)
