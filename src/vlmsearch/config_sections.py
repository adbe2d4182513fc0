"""Pieces of `vlmsearch.config` kept in their own module (re-exported there): the
candidate-count specs of ``search.candidate_count`` / ``search.count_prior``
(`belief.count`, docs/unknown_count.md) and the ``team`` section (docs/team.md).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from vlmsearch.errors import ConfigError

__all__ = [
    "MAX_BUDGET_K",
    "MAX_CANDIDATES",
    "MAX_GRID_SIDE",
    "MAX_PLAN_ELEMENTS",
    "MAX_ROBOTS",
    "MAX_SENSOR_RADIUS",
    "MAX_STEPS",
    "TeamConfig",
    "check_count_specs",
    "check_finite",
    "check_int",
    "count_support_max",
    "parse_candidate_count",
    "parse_count_prior",
]


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


# -- bounds that keep one episode on a 2-core, 24 GiB machine --------------------------------
# Measured with one EIG episode (the hungriest planner): a 1024 x 1024 grid holds 2.3 GB
# (4096 x 4096 went past 24 GB), sensor radius 16 at horizon 5 3.7 GB; 10 000 candidates
# or 20 000 steps of the random planner stay under 0.3 GB. Larger values are refused by
# the dataclasses (library and `--set` alike), with the bound in the message.

#: Largest grid side (world.width, world.height).
MAX_GRID_SIDE = 1024
#: Most candidates in a world (world.n_candidates, the top of n_candidates_range) and the
#: largest N a count prior or ``assumed:K`` may name.
MAX_CANDIDATES = 10_000
#: Largest sensor footprint radius (sensor.radius; image_radius <= radius).
MAX_SENSOR_RADIUS = 16
#: Most steps of one episode (search.t_max): ~100 s at 1 ms a step, ~15 min with EIG.
MAX_STEPS = 100_000
#: Largest ``search.query_policy=budget:k=K``: no step offers more looks (a footprint of
#: radius 16 has 33^2 = 1089 cells), and K = 10^6 allocated 923 MiB a step.
MAX_BUDGET_K = 10_000
#: Most robots in a team (each plans every step: 64 robots take ~5 s a team step).
MAX_ROBOTS = 64
#: Most (path, step, footprint cell) entries the EIG planner scores at once, 8^H · H ·
#: (2R + 1)^2 (~20 bytes each: 200 M ≈ 4 GB; horizon 7 with radius 4 needed over 11 GB).
MAX_PLAN_ELEMENTS = 200_000_000


def check_int(value: Any, name: str, lo: int, hi: int | None = None) -> None:
    """`value` is an integer (not a bool) in [lo, hi]; else one-line ConfigError naming `name`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    n = int(value)
    _check(n >= lo, f"{name} must be >= {lo}, got {n}")
    if hi is not None:
        _check(n <= hi, f"{name} must be at most {hi}, got {n}")


def check_finite(value: Any, name: str, lo: float, hi: float) -> None:
    """`value` is a finite real number in [lo, hi] (NaN and ±inf refused); else ConfigError."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and lo <= value <= hi
    _check(ok, f"{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")


def parse_candidate_count(spec: str) -> tuple[str, int | None]:
    """``known`` | ``assumed:K`` (K >= 1) | ``unknown`` → (mode, K or None); else ConfigError."""
    s = str(spec).strip()
    if s in ("known", "unknown"):
        return s, None
    mode, _, k = s.partition(":")
    if mode == "assumed":
        try:
            n = int(k)
        except ValueError:
            n = 0
            _check(False, f"candidate_count {s!r}: assumed:K needs an integer K >= 1")
        _check(n >= 1, f"candidate_count {s!r}: assumed:K needs K >= 1")
        _check(n <= MAX_CANDIDATES, f"candidate_count {s!r}: K must be at most {MAX_CANDIDATES}")
        return "assumed", n
    raise ConfigError(f"candidate_count {s!r}: use known, assumed:K or unknown")


def parse_count_prior(spec: str) -> tuple[str, float, float]:
    """``uniform:LO,HI`` (1 <= LO <= HI) or ``poisson:MEAN`` (MEAN > 0) → (kind, a, b)."""
    s = str(spec).strip()
    kind, _, rest = s.partition(":")
    vals = [v.strip().partition("=")[2] or v.strip() for v in rest.replace(":", ",").split(",")]
    try:
        nums = [float(v) for v in vals if v]
    except ValueError:
        nums = []
    if kind == "uniform" and len(nums) == 2 and all(float(x).is_integer() for x in nums):
        lo, hi = int(nums[0]), int(nums[1])
        _check(lo >= 1, f"count_prior {s!r}: needs LO >= 1")
        _check(lo <= hi, f"count_prior {s!r}: needs LO <= HI")
        _check(hi <= MAX_CANDIDATES, f"count_prior {s!r}: HI must be at most {MAX_CANDIDATES}")
        return "uniform", float(lo), float(hi)
    if kind == "poisson" and len(nums) == 1:
        _check(math.isfinite(nums[0]) and nums[0] > 0, f"count_prior {s!r}: the mean must be > 0")
        _check(
            nums[0] <= MAX_CANDIDATES,
            f"count_prior {s!r}: the mean must be at most {MAX_CANDIDATES}",
        )
        return "poisson", nums[0], 0.0
    raise ConfigError(f"count_prior {s!r}: use uniform:LO,HI or poisson:MEAN")


def count_support_max(count_prior: str, n_cells: int) -> int:
    """The largest N of a count prior on a grid of `n_cells` (a Poisson is truncated at
    ⌈mean + 8·√mean + 10⌉, where its tail is below 1e-15)."""
    kind, a, b = parse_count_prior(count_prior)
    top = int(b) if kind == "uniform" else math.ceil(a + 8.0 * math.sqrt(a) + 10.0)
    return min(top, int(n_cells))


def check_count_specs(candidate_count: str, count_prior: str) -> None:
    """Validate ``search.candidate_count`` and ``search.count_prior`` (ConfigError)."""
    parse_candidate_count(candidate_count)
    parse_count_prior(count_prior)


@dataclass(frozen=True)
class TeamConfig:
    """A team of robots sharing the search (`vlmsearch.team`, docs/team.md).

    `robots` = 1 is the paper's single robot (every other field is then ignored, and the
    episode runs today's single-robot loop). `starts`: one cell per robot (None: spread
    around the grid centre, `world.team.default_starts`). `sharing`: "full" (one belief fed
    by every robot), "none" (a belief per robot; the team stops when any robot's reaches
    η) or "periodic:M" (own beliefs, evidence fused every M steps). `planning`:
    "coordinated" (sequential greedy EIG) or "independent". `max_queries_per_step`: a
    shared VLM budget per team step, allocated by semantic EIG (None: no cap).
    """

    robots: int = 1
    starts: tuple[tuple[int, int], ...] | None = None
    sharing: str = "full"
    planning: str = "coordinated"
    max_queries_per_step: int | None = None

    def __post_init__(self) -> None:
        check_int(self.robots, "team.robots", 1, MAX_ROBOTS)
        self.sharing_period  # noqa: B018 (validates the sharing spec)
        _check(
            self.planning in ("coordinated", "independent"),
            f"team.planning must be 'coordinated' or 'independent', got {self.planning!r}",
        )
        if self.max_queries_per_step is not None:  # None: no cap
            check_int(self.max_queries_per_step, "team.max_queries_per_step", 1)
        if self.starts is not None:
            starts = tuple((int(x), int(y)) for x, y in self.starts)
            object.__setattr__(self, "starts", starts)
            _check(
                len(starts) == self.robots,
                f"team.starts names {len(starts)} cells for {self.robots} robots",
            )
            _check(len(set(starts)) == len(starts), "team.starts: two robots share a start cell")

    @property
    def sharing_period(self) -> int | None:
        """Steps between evidence fusions: 1 for "full", None for "none", M for "periodic:M"."""
        s = str(self.sharing).strip()
        if s == "full":
            return 1
        if s == "none":
            return None
        kind, sep, m = s.partition(":")
        if kind == "periodic" and sep:
            try:
                period = int(m)
            except ValueError:
                raise ConfigError(f"team.sharing={s}: M must be an integer >= 1") from None
            _check(period >= 1, f"team.sharing={s}: M must be >= 1")
            return period
        raise ConfigError(f"unknown team.sharing {s!r}; known: full, none, periodic:M (M >= 1)")
