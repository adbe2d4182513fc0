"""The environment's ``rgb_array`` picture: the true map, the robot, its trail and view.

For people watching an episode (the render is never an observation): each candidate is
drawn as a tile in its true colour (the target with a gold frame), the robot's trail as
grey cells, its sensor footprint as a blue outline and the robot as a black disc.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlmsearch.world.simulator import World

__all__ = ["CELL_PX", "render_map"]

#: Pixels per grid cell.
CELL_PX = 16

_COLOURS = {
    "red": (220, 50, 47),
    "blue": (38, 110, 210),
    "green": (60, 170, 70),
    "yellow": (235, 200, 40),
    "purple": (140, 70, 180),
    "orange": (245, 140, 30),
}


def render_map(
    world: World, position: tuple[int, int], trail: Sequence[tuple[int, int]], radius: int
) -> np.ndarray:
    """(H·16, W·16, 3) uint8 image; row 0 is y = 0 (top), column 0 is x = 0."""
    w, h = world.scenario.shape
    c = CELL_PX
    img = np.full((h * c, w * c, 3), 245, dtype=np.uint8)
    img[::c, :, :] = 215  # grid lines
    img[:, ::c, :] = 215
    for x, y in set(trail):
        img[y * c + 1 : (y + 1) * c, x * c + 1 : (x + 1) * c] = 225
    target = world.scenario.target.cell
    for cand in world.scenario.candidates:
        x, y = cand.cell
        colour = _COLOURS.get(cand.attribute_dict().get("color", ""), (120, 120, 120))
        if cand.cell == target:
            img[y * c + 1 : (y + 1) * c, x * c + 1 : (x + 1) * c] = (212, 175, 55)
        img[y * c + 3 : (y + 1) * c - 2, x * c + 3 : (x + 1) * c - 2] = colour
    # sensor footprint outline
    x0, y0 = max(position[0] - radius, 0), max(position[1] - radius, 0)
    x1, y1 = min(position[0] + radius + 1, w), min(position[1] + radius + 1, h)
    blue = (30, 90, 200)
    img[y0 * c, x0 * c : x1 * c] = blue
    img[y1 * c - 1, x0 * c : x1 * c] = blue
    img[y0 * c : y1 * c, x0 * c] = blue
    img[y0 * c : y1 * c, x1 * c - 1] = blue
    # the robot
    yy, xx = np.mgrid[0:c, 0:c]
    disc = (xx - c / 2 + 0.5) ** 2 + (yy - c / 2 + 0.5) ** 2 <= (c * 0.32) ** 2
    px, py = position
    tile = img[py * c : (py + 1) * c, px * c : (px + 1) * c]
    tile[disc] = (20, 20, 20)
    return img
