"""Shared pytest configuration."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=40, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

# Figures in PNG only (the study figures' PDF and SVG copies take as long to draw as the PNG
# and no test but tests/study/test_figures.py reads them; that one sets all formats back).
os.environ.setdefault("VLMSEARCH_FIGURES", "png")
