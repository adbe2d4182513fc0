"""Observation quality computed from an image alone: the agent's image-quality metric.

`image_quality` estimates how sharp the object's silhouette is (a no-reference
edge-width measure); calibration bins it to fit reliability weights (paper §III-C),
so it never sees the simulator's blur value. Its users are the agent's perception
pipeline (`vlm.perception_pipeline`), the interface and calibration studies; it rests on
the segmentation of `vlm.pixels`, which the embedded VLM reads too.
"""

from __future__ import annotations

import numpy as np

from vlmsearch.numerics import order_quantile
from vlmsearch.vlm.pixels import ObjectSegmentation, sample_rays, segment_object
from vlmsearch.world.render import BLUR_SIGMA_FRACTION

__all__ = [
    "edge_width",
]

#: Rays of the edge-width scan.
N_RAYS = 32


def edge_width(seg: ObjectSegmentation) -> float:
    """Median edge blur sigma of the silhouette, in pixels.

    Along a ray crossing a Gaussian-blurred edge of std sigma, alpha is a normal
    CDF Phi and integral Phi (1 - Phi) d rho = sigma / sqrt(pi); the median over
    rays is robust to corners and rays grazing an edge. A sharp anti-aliased edge
    reads about 0.55 px. Returns NaN when no object was found.
    """
    if not seg.found:
        return float("nan")
    s, step, _, _ = sample_rays(seg.alpha, N_RAYS)
    width = (s * (1.0 - s)).sum(axis=1) * np.float32(step * np.sqrt(np.pi))
    return order_quantile(width, 0.5)


def image_quality(image: np.ndarray) -> float:
    """Observation-quality score in [0, 1] (higher is sharper), from the pixels alone.

    quality = clip(1 - sigma_edge / sigma_ref, 0, 1), where sigma_edge is the
    silhouette's estimated edge blur (`edge_width`) and sigma_ref = side / 16
    pixels is only a unit (the renderer's strongest blur, 4 px at 64x64). On
    rendered views it falls linearly with blur: about 0.86 at blur 0, 0.45 at
    0.5 and 0.03 at 1.0 (standard deviation about 0.05 between views), and it is
    the same for every colour, shape and pattern because the coverage estimate
    removes the pattern. An image with no coloured object scores 0. About
    0.15 ms at 64x64.
    """
    seg = segment_object(image)
    if not seg.found:
        return 0.0
    ref = min(image.shape[:2]) * BLUR_SIGMA_FRACTION
    return float(np.clip(1.0 - edge_width(seg) / ref, 0.0, 1.0))
