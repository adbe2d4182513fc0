"""Write the built-in floor plans, ``src/vlmsearch/world/maps/{apartment,office,warehouse}.txt``.

Deterministic (no randomness): each plan is drawn from rectangles — rooms carved out of
solid wall, then walls, doors and furniture — in image coordinates (column, row; row 0 is
the top, the first line of the text map). Before writing, every plan is checked: size
within 40..100 cells a side, every free cell in one connected region under the FloorPlan
motion rule, the centre cell free (the default start is the free cell nearest the centre),
and no diagonal one-cell gap (two walls meeting only at a corner between two free cells).

    python tools/make_builtin_maps.py          # rewrite the files
    python tools/make_builtin_maps.py --check  # exit 1 if a file differs from what it writes
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "vlmsearch" / "world" / "maps"
sys.path.insert(0, str(ROOT / "src"))

from vlmsearch.world.floorplan import FloorPlan  # noqa: E402


class Plan:
    """A (rows, cols) drawing board: True = free. Rectangles are [c0, c1) x [r0, r1)."""

    def __init__(self, width: int, height: int) -> None:
        self.free = np.zeros((height, width), dtype=bool)  # solid wall to start with

    def room(self, c0: int, r0: int, c1: int, r1: int) -> None:
        self.free[r0:r1, c0:c1] = True

    def block(self, c0: int, r0: int, c1: int, r1: int) -> None:
        """A wall or a piece of furniture (shelf, bed, desk): not free."""
        self.free[r0:r1, c0:c1] = False

    def door(self, c0: int, r0: int, c1: int, r1: int) -> None:
        self.free[r0:r1, c0:c1] = True

    def text(self, header: list[str]) -> str:
        rows = ["".join("." if v else "#" for v in row) for row in self.free]
        return "\n".join([*(f"; {h}" for h in header), *rows]) + "\n"


def apartment() -> tuple[Plan, str]:
    """A two-bedroom flat, 12 m x 12 m: living room, kitchen, bathroom above a hall; two
    bedrooms and a utility room below it. Doors 3 cells (0.9 m), walls 1 cell (0.3 m)."""
    w, h = 40, 40
    p = Plan(w, h)
    p.room(1, 1, w - 1, h - 1)
    # the hall: rows 18..21, walls on rows 17 and 22
    p.block(1, 17, w - 1, 18)
    p.block(1, 22, w - 1, 23)
    # top: living room (cols 1..18) | kitchen (20..29) | bathroom (31..38)
    p.block(19, 1, 20, 17)
    p.block(30, 1, 31, 17)
    # bottom: bedroom 1 (1..14) | bedroom 2 (16..27) | utility (29..38)
    p.block(15, 23, 16, h - 1)
    p.block(28, 23, 29, h - 1)
    # doors from the hall (3 cells), and living room <-> kitchen
    p.door(7, 17, 13, 18)  # the living room opens wide onto the hall (6 cells)
    p.door(23, 17, 26, 18)
    p.door(33, 17, 36, 18)
    p.door(6, 22, 9, 23)
    p.door(20, 22, 23, 23)
    p.door(32, 22, 35, 23)
    p.door(19, 6, 20, 9)
    # furniture: sofa and coffee table, kitchen counter and dining table, bath, beds, desk
    p.block(3, 3, 12, 5)  # sofa against the top wall
    p.block(5, 8, 10, 10)  # coffee table
    p.block(20, 1, 30, 3)  # kitchen counter along the top wall
    p.block(23, 8, 27, 12)  # dining table
    p.block(34, 1, 39, 6)  # bath tub
    p.block(2, 30, 9, 39)  # double bed in bedroom 1
    p.block(12, 34, 15, 39)  # wardrobe
    p.block(21, 32, 27, 39)  # bed in bedroom 2
    p.block(16, 23, 19, 26)  # desk
    p.block(34, 33, 39, 39)  # washing machine and shelves
    header = [
        "apartment: a two-bedroom flat: living room, kitchen, bathroom, two bedrooms "
        "and a utility room off a hall",
        f"size: {w}x{h} cells = {w * 0.3:.1f} m x {h * 0.3:.1f} m",
        "resolution: 0.3",
    ]
    return p, "\n".join(header)


def office() -> tuple[Plan, str]:
    """An office floor, 30 m x 20 m: a long corridor (2 m) with offices, a meeting room, an
    open-plan room and a kitchenette off it. Doors 2 cells (1 m), walls 1 cell (0.5 m)."""
    w, h = 60, 40
    p = Plan(w, h)
    p.room(1, 1, w - 1, h - 1)
    # the corridor: rows 18..21; a lobby at the west end (cols 1..8, rows 14..25)
    p.block(9, 17, w - 1, 18)
    p.block(9, 22, w - 1, 23)
    p.block(1, 13, 9, 14)
    p.block(1, 26, 9, 27)
    p.block(9, 1, 10, 18)  # the lobby opens onto the corridor only (rows 18..21)
    p.block(9, 22, 10, h - 1)
    # north side: three offices (cols 10..39) | meeting room (41..58)
    for c in (20, 30, 40):
        p.block(c, 1, c + 1, 17)
    for c0 in (10, 21, 31):
        p.door(c0 + 3, 17, c0 + 5, 18)
        p.block(c0 + 1, 2, c0 + 5, 5)  # a desk by the window
    p.door(44, 17, 46, 18)
    p.door(54, 17, 56, 18)
    p.block(44, 6, 55, 11)  # the meeting table
    # south side: open-plan room (10..33) | kitchenette (35..46) | an office (48..58)
    for c in (34, 47):
        p.block(c, 23, c + 1, h - 1)
    p.door(14, 22, 16, 23)
    p.door(28, 22, 30, 23)
    for c0 in range(13, 31, 6):  # desk islands in the open-plan room
        p.block(c0, 27, c0 + 3, 29)
        p.block(c0, 33, c0 + 3, 35)
    p.door(39, 22, 41, 23)
    p.block(35, 36, 47, 39)  # the kitchen counter
    p.block(39, 28, 43, 31)  # the kitchen table
    p.door(51, 22, 53, 23)
    p.block(50, 34, 56, 38)  # a desk
    # lobby: a reception desk, and two small rooms off it (a store room and the toilets)
    p.block(3, 16, 5, 24)
    p.door(4, 13, 6, 14)
    p.door(4, 26, 6, 27)
    header = [
        "office: an office floor: a long corridor with offices, a meeting room, an "
        "open-plan room and a kitchenette off it, a lobby at the west end",
        f"size: {w}x{h} cells = {w * 0.5:.0f} m x {h * 0.5:.0f} m",
        "resolution: 0.5",
    ]
    return p, "\n".join(header)


def warehouse() -> tuple[Plan, str]:
    """A warehouse hall, 30 m x 24 m: eleven shelf rows (1 m deep, 1.5 m aisles) in two
    banks split by a cross aisle, a loading area with pallets and a dock office."""
    w, h = 60, 48
    p = Plan(w, h)
    p.room(1, 1, w - 1, h - 1)
    # shelf racks: 2 cells deep, aisles 3 cells; north bank rows 4..20, south bank 26..35
    for c0 in range(4, 56, 5):
        p.block(c0, 4, c0 + 2, 21)
        p.block(c0, 26, c0 + 2, 36)
    # loading area (rows 38..46): pallets, and the dock office in the south-east corner
    for c0 in range(4, 38, 7):
        p.block(c0, 41, c0 + 3, 43)
    p.block(45, 38, 46, h - 1)
    p.block(46, 38, w - 1, 39)
    p.door(45, 42, 46, 44)
    p.block(49, 43, 53, 46)  # the office desk
    header = [
        "warehouse: a warehouse hall: eleven shelf rows in two banks with aisles and a "
        "cross aisle, a loading area with pallets and a dock office",
        f"size: {w}x{h} cells = {w * 0.5:.0f} m x {h * 0.5:.0f} m",
        "resolution: 0.5",
    ]
    return p, "\n".join(header)


MAPS: dict[str, Callable[[], tuple[Plan, str]]] = {
    "apartment": apartment,
    "office": office,
    "warehouse": warehouse,
}


def check(name: str, plan: Plan) -> FloorPlan:
    """Raise AssertionError unless `plan` is a fit built-in (see the module docstring)."""
    rows = plan.free
    fp = FloorPlan(rows[::-1].T.copy(), name=name)
    w, h = fp.shape
    assert 40 <= w <= 100 and 40 <= h <= 100, f"{name}: {w}x{h}"
    centre = (w // 2, h // 2)
    assert fp.is_free(centre), f"{name}: the centre {centre} is a wall"
    assert fp.component_of(centre).sum() == fp.n_free, f"{name}: free cells not connected"
    a, b = rows[:-1, :-1], rows[1:, 1:]
    c, d = rows[:-1, 1:], rows[1:, :-1]
    gaps = (a & b & ~c & ~d) | (c & d & ~a & ~b)
    assert not gaps.any(), f"{name}: diagonal gap at {np.argwhere(gaps)[:3].tolist()}"
    return fp


def main(argv: list[str]) -> int:
    stale = []
    for name, make in MAPS.items():
        plan, header = make()
        fp = check(name, plan)
        header_lines = [
            *header.split("\n"),
            f"free cells: {fp.n_free}",
            "drawn by tools/make_builtin_maps.py; '#' wall, '.' free, the first row is the top",
        ]
        text = plan.text(header_lines)
        target = OUT / f"{name}.txt"
        if "--check" in argv:
            if not target.exists() or target.read_text() != text:
                stale.append(name)
            continue
        target.write_text(text)
        print(f"{target.relative_to(ROOT)}: {fp.shape[0]}x{fp.shape[1]}, {fp.n_free} free")
    if stale:
        print(f"stale: {', '.join(stale)} (run tools/make_builtin_maps.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
