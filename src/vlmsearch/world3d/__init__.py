"""The 3D first-person world (issue 29): MiniWorld scenes built from floor plans, panoramas
with depth, a detector model on simulator truth, and crops for the VLM.

Importing this package loads no engine: `world3d.scene.build_scene` starts MiniWorld
headless on first use (`world3d.headless`), so the pure maths (`coords`, `volume`,
`camera`'s projection, `detector`, `crops`) works without the ``3d`` extra.
"""

from __future__ import annotations

__all__: list[str] = []
