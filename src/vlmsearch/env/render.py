"""The environment's ``rgb_array`` picture: the true map, the robot, its trail and view.

For people watching an episode (the render is never an observation): each candidate is
drawn as a tile in its true colour (the target with a gold frame), the robot's trail as
grey cells, its sensor footprint as a blue outline and the robot as a black disc. On a
map (`World.floor_plan` with walls) the walls are dark (`WALL_RGB`) and the cells the sensor
sees from the robot's cell (line of sight, `world.visibility`) are tinted blue inside the
outline, and the picture is the map's image (ROS: row y = H − 1 on top); on the open grid
the picture is the one of before (row 0 is y = 0), pixel for pixel.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vlmsearch.world.floorplan import FloorPlan
from vlmsearch.world.simulator import World
from vlmsearch.world.visibility import visibility

__all__ = ["CELL_PX", "WALL_RGB", "render_map"]

#: Pixels per grid cell.
CELL_PX = 16

#: Wall cells of a floor plan.
WALL_RGB = (31, 41, 55)  # #1f2937: the replay page's, the GIF's and the team viewer's
#: The cells in view on a map.
_VIEW_RGB = (205, 220, 245)

_COLOURS = {
    "red": (220, 50, 47),
    "blue": (38, 110, 210),
    "green": (60, 170, 70),
    "yellow": (235, 200, 40),
    "purple": (140, 70, 180),
    "orange": (245, 140, 30),
}


def render_map(
    world: World,
    position: tuple[int, int],
    trail: Sequence[tuple[int, int]],
    radius: int,
    floor_plan: FloorPlan | None = None,
) -> np.ndarray:
    """(H·16, W·16, 3) uint8 image; column 0 is x = 0, row 0 is y = 0 (top) on the open grid
    and y = H − 1 on a map (the map's image, as `vlmsearch map show` draws it).

    `floor_plan` (default: the world's) draws the walls and the cells in view.
    """
    w, h = world.scenario.shape
    c = CELL_PX
    plan = floor_plan if floor_plan is not None else world.floor_plan
    img = np.full((h * c, w * c, 3), 245, dtype=np.uint8)
    if plan is not None and not plan.is_open:
        seen = visibility(plan, radius).cells(position)
        cells = np.zeros((h, w), dtype=bool)
        cells[seen[:, 1], seen[:, 0]] = True
        img[np.kron(cells, np.ones((c, c), dtype=bool))] = _VIEW_RGB
        img[np.kron(~plan.free.T, np.ones((c, c), dtype=bool))] = WALL_RGB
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
    if plan is not None and not plan.is_open:
        return np.ascontiguousarray(img[::-1])
    return img
