"""Configuration as data: frozen dataclasses and named presets.

Every constant the paper leaves open (field of view, detection model, blur
range, image size, query policy) lives here, not in code. `PRESETS["paper"]`
is the paper's §V-B setting; `PRESETS["quick"]` is a small version for smoke
runs. Use `dataclasses.replace` (or `Preset.with_overrides`) to vary one field.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vlmsearch.config3d import Engine3DConfig
from vlmsearch.errors import ConfigError
from vlmsearch.registry import parse_spec

__all__ = [
    "IN_PROCESS_BACKENDS",
    "MAX_BUDGET_K",
    "MAX_CANDIDATES",
    "MAX_GRID_SIDE",
    "MAX_PLAN_ELEMENTS",
    "MAX_ROBOTS",
    "MAX_SENSOR_RADIUS",
    "MAX_STEPS",
    "PRESETS",
    "SEED_MAX",
    "BackendConfig",
    "BlurConfig",
    "PlannerConfig",
    "Preset",
    "SearchConfig",
    "SensorConfig",
    "TeamConfig",
    "VLMConfig",
    "WorldConfig",
    "apply_overrides",
    "check_count_specs",
    "check_finite",
    "check_int",
    "count_support_max",
    "get_preset",
    "override_keys",
    "parse_candidate_count",
    "parse_config_spec",
    "parse_count_prior",
    "parse_override",
]


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


#: A registered name (planner, backend): letters, digits, ``-``, ``_`` and ``.``.
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]*")

#: Backends that run in this process (no server, no capabilities, no rate limits).
IN_PROCESS_BACKENDS = ("embedded", "embedded-ideal")


# -- bounds that keep one episode on a 2-core, 24 GiB machine --------------------------------
# Measured with one EIG episode (the hungriest planner): a 1024 x 1024 grid holds 2.3 GB
# (4096 x 4096 went past 24 GB), sensor radius 16 at horizon 5 3.7 GB; 10 000 candidates
# or 20 000 steps of the random planner stay under 0.3 GB. Larger values are refused by
# the dataclasses (library and `--set` alike), with the bound in the message.

#: Largest grid side (world.width, world.height).
#: Largest seed a run takes: trial seeds (seed + i) are int64 columns of trials.parquet.
SEED_MAX = 2**63 - 1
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
#: Largest ``search.horizon``: the branch-and-bound search's (`planning.bnb`); enumeration
#: plans up to 7 (a run with a planner that cannot plan that far stops at its start).
MAX_SEARCH_HORIZON = 10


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


def parse_config_spec(
    spec: str, field: str, forms: Mapping[str, tuple[str, ...]], usage: str
) -> tuple[str, dict[str, Any]]:
    """A config field's spec in the one grammar ``name:key=value:...`` (`registry.parse_spec`).

    `forms` maps each allowed name to its keys, all required, in the order bare values fill
    them (the documented shorthands: ``assumed:12`` = ``assumed:k=12``). The text is kept
    as written (files keep their values); a mistake is one `ConfigError` naming `field`.
    """
    text = str(spec).strip()
    name = text.split(":", 1)[0].strip().lower()
    keys = forms.get(name)
    if keys is None:
        raise ConfigError(f"{field} {text!r}: use {usage}")
    try:
        params = parse_spec(text, positional=keys).params
    except ConfigError as exc:
        raise ConfigError(f"{field} {text!r}: {exc} (use {usage})") from None
    wrong = [k for k in params if k not in keys]
    missing = [k for k in keys if k not in params]
    if wrong or missing:
        raise ConfigError(f"{field} {text!r}: use {usage}")
    return name, params


def _spec_int(value: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(value, float) and value.is_integer():  # ``uniform:1.0,5.0`` as before
        value = int(value)
    _check(
        isinstance(value, int) and not isinstance(value, bool),
        f"{what} needs an integer >= {lo}",
    )
    _check(value >= lo, f"{what} needs a value >= {lo}")
    _check(value <= hi, f"{what} must be at most {hi}")
    return int(value)


_CANDIDATE_COUNT = {"known": (), "unknown": (), "assumed": ("k",)}
_COUNT_PRIOR = {"uniform": ("lo", "hi"), "poisson": ("mean",)}


def parse_candidate_count(spec: str) -> tuple[str, int | None]:
    """``known`` | ``unknown`` | ``assumed:k=K`` (shorthand ``assumed:K``, 1 <= K) → (mode,
    K or None); else ConfigError."""
    usage = "known, unknown or assumed:k=K (assumed:K), K >= 1"
    mode, params = parse_config_spec(spec, "candidate_count", _CANDIDATE_COUNT, usage)
    if mode != "assumed":
        return mode, None
    what = f"candidate_count {str(spec).strip()!r}: assumed:K"
    return mode, _spec_int(params["k"], what, 1, MAX_CANDIDATES)


def parse_count_prior(spec: str) -> tuple[str, float, float]:
    """``uniform:lo=LO:hi=HI`` (1 <= LO <= HI; shorthands ``uniform:LO:HI`` and the older
    ``uniform:LO,HI``) or ``poisson:mean=MEAN`` (MEAN > 0; ``poisson:MEAN``) → (kind, a, b)."""
    s = str(spec).strip()
    usage = "uniform:lo=LO:hi=HI (uniform:LO,HI) or poisson:mean=MEAN (poisson:MEAN)"
    # the comma of ``uniform:LO,HI`` (written before the one grammar) separates parameters
    kind, params = parse_config_spec(s.replace(",", ":"), "count_prior", _COUNT_PRIOR, usage)
    if kind == "uniform":
        lo = _spec_int(params["lo"], f"count_prior {s!r}: LO", 1, MAX_CANDIDATES)
        hi = _spec_int(params["hi"], f"count_prior {s!r}: HI", 1, MAX_CANDIDATES)
        _check(lo <= hi, f"count_prior {s!r}: needs LO <= HI")
        return "uniform", float(lo), float(hi)
    mean = params["mean"]
    ok = isinstance(mean, int | float) and not isinstance(mean, bool) and mean > 0
    _check(ok, f"count_prior {s!r}: the mean must be a number > 0")
    _check(mean <= MAX_CANDIDATES, f"count_prior {s!r}: the mean must be at most {MAX_CANDIDATES}")
    return "poisson", float(mean), 0.0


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


#: The world engines `world.engine` names.
WORLD_ENGINES = ("grid", "miniworld")


@dataclass(frozen=True)
class WorldConfig:
    """The simulated environment (paper §V-B)."""

    width: int = 20
    height: int = 20
    n_candidates: int = 10
    vocabulary: str = "paper"
    #: Fraction of distractors that are *hard* (share >= 1 described attribute with
    #: the target and differ on >= 1); the rest are random non-matching objects.
    hard_fraction: float = 1.0
    #: Target description; None samples a full description (every attribute) per seed.
    description: str | None = None
    #: Side of the square RGB image of one candidate view, in pixels.
    image_size: int = 64
    #: Robot start cell; None starts at the grid centre (W//2, H//2).
    start: tuple[int, int] | None = None
    #: Persistent per-object appearance variation (0 = every object of a kind looks alike,
    #: up to the per-view jitter): each candidate keeps its own small hue offset and size
    #: factor in every view, scaled by this amount in [0, 1] (`world.render`).
    appearance_jitter: float = 0.0
    #: Candidate count drawn per seed uniformly from LO..HI (inclusive); None: `n_candidates`
    #: for every seed (docs/unknown_count.md).
    n_candidates_range: tuple[int, int] | None = None
    #: A floor plan (docs/maps.md): ``builtin:NAME``, a ROS map YAML, an image or a text map.
    #: None: the paper's open grid of width x height. With a map the world's shape is the
    #: map's (width and height are not read) and the default start is the free cell nearest
    #: its centre (`world.layout`).
    map: str | None = None
    #: The world engine (docs/world3d.md): "grid", the paper's top-down grid with rendered
    #: object views, or "miniworld", first-person views of a 3D world (the ``3d`` extra).
    engine: str = "grid"

    def __post_init__(self) -> None:
        check_int(self.width, "world.width", 1, MAX_GRID_SIDE)
        _check(
            self.engine in WORLD_ENGINES,
            f"world.engine must be one of {', '.join(WORLD_ENGINES)}, got {self.engine!r}",
        )
        check_int(self.height, "world.height", 1, MAX_GRID_SIDE)
        if self.map is not None:
            _check(
                isinstance(self.map, str) and self.map.strip() != "",
                f"world.map must name a map (builtin:NAME or a file), got {self.map!r}",
            )
        if self.n_candidates_range is not None:
            lo, hi = self.n_candidates_range
            check_int(lo, "world.n_candidates_range LO", 1)
            _check(lo <= hi, f"n_candidates_range needs LO <= HI, got {lo},{hi}")
            check_int(hi, "world.n_candidates_range HI", 1, MAX_CANDIDATES)
        _check(0.0 <= self.appearance_jitter <= 1.0, "appearance_jitter must be in [0, 1]")
        check_int(self.n_candidates, "world.n_candidates", 1, MAX_CANDIDATES)
        _check(0.0 <= self.hard_fraction <= 1.0, "hard_fraction must be in [0, 1]")
        check_int(self.image_size, "world.image_size", 16, 512)
        if self.start is not None:
            x, y = self.start
            check_int(x, "world.start x", 0)
            check_int(y, "world.start y", 0)
            if self.map is None:  # on a map, `world.layout` checks the start against the map
                _check(0 <= x < self.width and 0 <= y < self.height, "start must lie on the grid")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def start_cell(self) -> tuple[int, int]:
        return self.start if self.start is not None else (self.width // 2, self.height // 2)


@dataclass(frozen=True)
class SensorConfig:
    """Occupancy sensor and camera.

    Detections (eq. 3–5) cover the square footprint of Chebyshev radius `radius` around
    the robot; the camera images (and the robot queries its VLM about) only the detected
    objects within Chebyshev radius `image_radius` (None: the same as `radius`).
    """

    radius: int = 1
    p_detect: float = 0.9
    p_false_alarm: float = 0.02
    image_radius: int | None = None

    @property
    def imaging_radius(self) -> int:
        """The camera's Chebyshev range (`image_radius`, or `radius` when None)."""
        return self.radius if self.image_radius is None else self.image_radius

    def __post_init__(self) -> None:
        check_int(self.radius, "sensor.radius", 0, MAX_SENSOR_RADIUS)
        if self.image_radius is not None:
            check_int(self.image_radius, "sensor.image_radius", 0, self.radius)
        _check(0.0 < self.p_detect <= 1.0, "p_detect must be in (0, 1]")
        _check(0.0 <= self.p_false_alarm < self.p_detect, "p_false_alarm must be in [0, p_detect)")


@dataclass(frozen=True)
class BlurConfig:
    """Per-query image degradation: blur level ~ Uniform[low, high] (paper: 0-100 %)."""

    low: float = 0.0
    high: float = 1.0
    #: Blur added per cell of Chebyshev distance d from robot to object: a view's blur is
    #: min(1, b + distance_slope · d), b the Uniform[low, high] draw (0: no distance blur).
    distance_slope: float = 0.0

    def __post_init__(self) -> None:
        _check(0.0 <= self.low <= self.high <= 1.0, "blur range must satisfy 0 <= low <= high <= 1")
        _check(
            math.isfinite(self.distance_slope) and self.distance_slope >= 0.0,
            "blur.distance_slope must be a finite number >= 0",
        )


@dataclass(frozen=True)
class SearchConfig:
    """Planner and stopping rule (paper §IV)."""

    horizon: int = 5
    eta: float = 0.95
    t_max: int = 400
    interface: str = "direct-score"
    #: Query policy: each step, every candidate detected in view is queried once,
    #: except from a cell it was already queried from (no re-query from the same cell).
    requery_same_cell: bool = False
    #: Stopping rule spec (`vlmsearch.planning.stopping`): None is the paper's eq. 18 at
    #: `eta`; e.g. "threshold:0.9" or "risk:eps=0.05:lam=0.993" (from `calibrate-stop`).
    stop: str | None = None
    #: Which camera views the agent sends to its VLM (`vlmsearch.planning.query_policy`):
    #: "every" (each view, the paper's), "selective:tau=T", "decisive:tau=T", "budget:k=K", ...
    query_policy: str = "every"
    #: What the agent is told about N (docs/unknown_count.md): "known" (the true N, the
    #: paper's), "assumed:K" (K whatever the truth) or "unknown" (inferred, `count_prior`).
    candidate_count: str = "known"
    #: Prior over N under ``unknown``: "uniform:LO,HI" or "poisson:MEAN" (`belief.count`).
    count_prior: str = "poisson:10"

    def __post_init__(self) -> None:
        check_count_specs(self.candidate_count, self.count_prior)
        # 8^7 paths is enumeration's limit (planning.paths.MAX_HORIZON; H = 7 needs ~2 GB
        # and ~75 ms per plan, H = 5 ~1.5 ms); H = 8..10 only with a planner that plans
        # that far (eig:search=bnb, `planning.base.check_horizon` when a run starts).
        check_int(self.horizon, "search.horizon", 1, MAX_SEARCH_HORIZON)
        _check(0.0 < self.eta < 1.0, "eta must be in (0, 1)")
        check_int(self.t_max, "search.t_max", 1, MAX_STEPS)


@dataclass(frozen=True)
class VLMConfig:
    """The embedded VLM's profile and failure-model constants (`vlmsearch.vlm.embedded`).

    `profile` names the base constants ("chat" or "ideal"); every other field, when not
    None, overrides that profile's value (documented in `vlm.embedded.PerceptionConfig`).
    Ignored by real-VLM backends.
    """

    profile: str = "chat"
    lapse_sharp: float | None = None
    lapse_degraded: float | None = None
    lapse_exponent: float | None = None
    overconfidence: float | None = None
    #: Share of object-attribute pairs the model persistently misreads (same wrong value
    #: in most views of that object), and the share of views in which it does.
    persistent_rate: float | None = None
    persistence: float | None = None

    def __post_init__(self) -> None:
        _check(self.profile in ("chat", "ideal"), "vlm.profile must be 'chat' or 'ideal'")
        for name in ("lapse_sharp", "lapse_degraded", "persistent_rate", "persistence"):
            v = getattr(self, name)
            _check(v is None or 0.0 <= v <= 1.0, f"vlm.{name} must be in [0, 1]")
        for name in ("lapse_exponent", "overconfidence"):  # inf would give NaN answers
            v = getattr(self, name)
            if v is not None:
                check_finite(v, f"vlm.{name}", 0.0, 100.0)

    def overrides(self) -> dict[str, float]:
        """The constants set here (the embedded VLM's `PerceptionConfig` field values)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name != "profile" and getattr(self, f.name) is not None
        }


@dataclass(frozen=True)
class BackendConfig:
    """The VLM backend a run queries (`vlm.query.build_vlm`), part of what a run is.

    `kind` names the backend registry (`vlm.query.BACKENDS`: ``embedded``, the offline VLM
    with its chat failure model; ``embedded-ideal``; ``openai``; plugins); `model` and
    `base_url` are its model and server (None: the backend's defaults); `capabilities`
    what a remote server lacks (``no-n,no-logprobs,no-json-schema``, comma-separated;
    it changes the requests). The embedded VLMs also read the preset's `vlm` section. Where
    answers come from (a response cache, replay) and client limits are not part of a run
    and stay with the study (`study.backends.BackendSpec`).
    """

    kind: str = "embedded"
    model: str | None = None
    base_url: str | None = None
    capabilities: str | None = None

    def __post_init__(self) -> None:
        _check(
            isinstance(self.kind, str) and _NAME.fullmatch(self.kind) is not None,
            f"backend.kind must be a backend name (embedded, embedded-ideal, openai), "
            f"got {self.kind!r}",
        )
        for name in ("model", "base_url", "capabilities"):
            v = getattr(self, name)
            _check(
                v is None or (isinstance(v, str) and v.strip() == v and v != ""),
                f"backend.{name} must be a non-blank string without surrounding spaces "
                f"(or none), got {v!r}",
            )
        if self.kind in IN_PROCESS_BACKENDS:
            _check(
                self.base_url is None,
                f"backend.base_url is for a remote backend; {self.kind} runs in-process",
            )
            _check(
                self.capabilities is None,
                f"backend.capabilities is for a remote backend; {self.kind} runs in-process",
            )


@dataclass(frozen=True)
class PlannerConfig:
    """The planner a run uses: a spec ``name`` or ``name:key=value:...`` over the planner
    registry (`vlmsearch.planning.PLANNERS`), e.g. ``eig:alpha=0.5:beta=0.5``.

    The default ``eig`` is the EIG planner with its own defaults (α = β = 0.5), what
    `vlmsearch episode` and `run_episode` have always run. The name and keys are checked
    against the registry when the planner is built (`planning.base.parse_planner`); a
    study's conditions replace this section, one condition at a time.
    """

    spec: str = "eig"

    def __post_init__(self) -> None:
        name = str(self.spec).split(":", 1)[0].strip()
        _check(
            isinstance(self.spec, str) and _NAME.fullmatch(name) is not None,
            f"planner.spec must be NAME or NAME:key=value:... (e.g. eig:alpha=0.5:beta=0.5), "
            f"got {self.spec!r}",
        )

    @property
    def name(self) -> str:
        """The planner's registered name (the spec's first part, lower case)."""
        return self.spec.split(":", 1)[0].strip().lower()


_SHARING = {"full": (), "none": (), "periodic": ("every",)}


@dataclass(frozen=True)
class TeamConfig:
    """A team of robots sharing the search (`vlmsearch.team`, docs/team.md).

    `robots` = 1 is the paper's single robot (every other field is then ignored, and the
    episode runs today's single-robot loop). `starts`: one cell per robot (None: spread
    around the grid centre, `world.team.default_starts`). `sharing`: "full" (one belief fed
    by every robot), "none" (a belief per robot; the team stops when any robot's reaches
    η) or "periodic:every=M" (shorthand "periodic:M"; own beliefs, evidence fused every M
    steps). `planning`: "coordinated" (sequential greedy EIG) or "independent".
    `max_queries_per_step`: a shared VLM budget per team step, allocated by semantic EIG
    (None: no cap).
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
        """Steps between evidence fusions: 1 for "full", None for "none", M for
        "periodic:every=M" ("periodic:M")."""
        usage = "full, none or periodic:every=M (periodic:M), M >= 1"
        mode, params = parse_config_spec(self.sharing, "team.sharing", _SHARING, usage)
        if mode == "periodic":
            return _spec_int(params["every"], f"team.sharing={self.sharing}: M", 1, MAX_STEPS)
        return 1 if mode == "full" else None


@dataclass(frozen=True)
class Preset:
    """A named, complete experiment setting."""

    name: str
    world: WorldConfig = field(default_factory=WorldConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    blur: BlurConfig = field(default_factory=BlurConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    vlm: VLMConfig = field(default_factory=VLMConfig)
    #: Trials per condition in the search study.
    trials: int = 40
    #: The robot team (default: one robot, the paper's setting).
    team: TeamConfig = field(default_factory=TeamConfig)
    #: The VLM backend (default: the embedded VLM, which also reads `vlm`).
    backend: BackendConfig = field(default_factory=BackendConfig)
    #: The planner of `run_episode` and `vlmsearch episode` (studies: their conditions).
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    #: The 3D world's settings (read only with ``world.engine=miniworld``).
    engine3d: Engine3DConfig = field(default_factory=Engine3DConfig)

    def __post_init__(self) -> None:
        check_int(self.trials, "trials", 1)
        hz, r = self.search.horizon, self.sensor.radius
        plan = 8**hz * hz * (2 * r + 1) ** 2  # the EIG planner's (path, step, footprint) scores
        _check(  # enumeration only (H <= 7); the branch and bound keeps O(H · block) nodes
            hz > 7 or plan <= MAX_PLAN_ELEMENTS,
            f"search.horizon={hz} with sensor.radius={r}: the EIG planner would score "
            f"8^{hz} paths x {hz} steps x {(2 * r + 1) ** 2} footprint cells ({plan / 1e6:.0f} M), "
            f"at most {MAX_PLAN_ELEMENTS // 10**6} M fit in memory; lower the horizon or radius",
        )
        if self.world.map is None:  # on a map `world.layout` checks these against its cells
            w, h = self.world.shape
            for x, y in self.team.starts or ():
                _check(0 <= x < w and 0 <= y < h, f"team.starts: cell ({x}, {y}) is off the grid")
            self.check_cells(w * h)

    def check_cells(self, n_cells: int) -> None:
        """Checks that need the number of (free) cells of the world: robots, the candidate
        count the agent is told and the count prior's support (`world.layout` calls it with
        a map's free cells)."""
        _check(
            self.team.robots <= n_cells,
            f"team.robots={self.team.robots}: more robots than the {n_cells} free cells",
        )
        mode, k = parse_candidate_count(self.search.candidate_count)
        rng_ = self.world.n_candidates_range
        n_hi = self.world.n_candidates if rng_ is None else rng_[1]
        if mode == "assumed" and k is not None:
            _check(k <= n_cells, f"candidate_count assumed:{k} exceeds the {n_cells} grid cells")
        if mode == "unknown":
            top = count_support_max(self.search.count_prior, n_cells)
            _check(
                top >= n_hi,
                f"count_prior {self.search.count_prior!r} cannot hold the world's N up to "
                f"{n_hi} (its support ends at N = {top})",
            )

    def to_dict(self) -> dict[str, Any]:
        """The preset as plain data.

        A section added after files were first written (`team`, `backend`, `planner`) is
        left out while it holds its defaults, so config.json and trace headers of a run
        that does not use it stay as before (`from_dict` reads it back as the default).
        """
        d = dataclasses.asdict(self)
        for name, default in _LATE_SECTIONS.items():
            if getattr(self, name) == default:
                del d[name]
        for (section, key), default in _LATE_FIELDS.items():
            if d[section][key] == default:
                del d[section][key]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Preset:
        try:
            world = dict(data.get("world", {}))
            if world.get("start") is not None:
                world["start"] = tuple(world["start"])
            if world.get("n_candidates_range") is not None:
                world["n_candidates_range"] = tuple(world["n_candidates_range"])
            return cls(
                name=str(data["name"]),
                world=WorldConfig(**world),
                sensor=SensorConfig(**data.get("sensor", {})),
                blur=BlurConfig(**data.get("blur", {})),
                search=SearchConfig(**data.get("search", {})),
                vlm=VLMConfig(**data.get("vlm", {})),
                trials=int(data.get("trials", 40)),
                team=TeamConfig(**data.get("team", {})),
                backend=BackendConfig(**data.get("backend", {})),
                planner=PlannerConfig(**data.get("planner", {})),
                engine3d=Engine3DConfig(**data.get("engine3d", {})),
            )
        except (TypeError, KeyError) as exc:
            raise ConfigError(f"invalid preset data: {exc}") from None

    def with_overrides(self, **sections: dict[str, Any]) -> Preset:
        """Return a copy with fields replaced, e.g. `with_overrides(world={"width": 30})`."""
        kwargs: dict[str, Any] = {}
        for section, values in sections.items():
            if section == "trials":
                kwargs["trials"] = values
                continue
            current = getattr(self, section, None)
            if current is None or not dataclasses.is_dataclass(current):
                raise ConfigError(f"unknown preset section {section!r}")
            try:
                kwargs[section] = dataclasses.replace(current, **values)  # type: ignore[type-var]
            except TypeError as exc:
                raise ConfigError(f"bad override for {section}: {exc}") from None
        return dataclasses.replace(self, **kwargs)


#: Sections left out of `Preset.to_dict` while at their defaults (see there).
#: Fields added to a section after files were first written, left out of `Preset.to_dict`
#: while they hold these defaults (so open-grid config.json and traces stay as before).
_LATE_FIELDS: dict[tuple[str, str], Any] = {("world", "map"): None, ("world", "engine"): "grid"}

_LATE_SECTIONS: dict[str, Any] = {
    "team": TeamConfig(),
    "backend": BackendConfig(),
    "planner": PlannerConfig(),
    "engine3d": Engine3DConfig(),
}

#: The first fit (docs/fit.md, `study fit --query-grid none`; presets `paper-v1`, `quick`):
#: p_detect 0.6, blur slope 0.6 with the viewing distance, 5 % of object-attribute pairs
#: persistently misread, fit to the paper's Random (20 %) and Coverage (72.7 %) convergence
#: and interface accuracy (0.89–0.93) over fixed choices (own appearance per object, a
#: persistent misreading in 85 % of views, lapses 0.5–3 %); every view queried.
_FITTED_V1: dict[str, dict[str, Any]] = {
    "world": {"appearance_jitter": 1.0},
    "sensor": {"p_detect": 0.6},
    "blur": {"distance_slope": 0.6},
    "vlm": {
        "persistent_rate": 0.05,
        "persistence": 0.85,
        "lapse_sharp": 0.005,
        "lapse_degraded": 0.03,
    },
}

#: The refit (docs/fit.md, `vlmsearch study fit`, issue 30): the same choices and targets,
#: plus the query policy fit to the paper's Spatial-EIG queries (16.2) only — 10 % pairs
#: persistently misread and `decisive:tau=0.0001` (ask when one more answer is expected to
#: raise max π by >= 1e-4; first looks always). Every other EIG number is a prediction.
_FITTED: dict[str, dict[str, Any]] = {
    **_FITTED_V1,
    "vlm": {**_FITTED_V1["vlm"], "persistent_rate": 0.1},
    "search": {"query_policy": "decisive:tau=0.0001"},
}

PRESETS: dict[str, Preset] = {
    "paper": Preset(name="paper").with_overrides(**_FITTED),
    #: The `paper` preset before the query policy joined the fit (issue 30): the first fit,
    #: every view queried. The pages measured before the refit rerun with it.
    "paper-v1": Preset(name="paper-v1").with_overrides(**_FITTED_V1),
    #: The first version's `paper` setting (3x3 view for detection and camera, p_d 0.9,
    #: no distance blur, VLM errors drawn afresh per view): the study runs at a ceiling.
    "wide-view": Preset(name="wide-view"),
    #: The first fit's regime on a small grid, for smoke runs and the test suite (its
    #: recorded behaviour; every view queried).
    "quick": Preset(
        name="quick",
        world=WorldConfig(width=12, height=12, n_candidates=6),
        search=SearchConfig(horizon=4, t_max=200),
        trials=6,
    ).with_overrides(**_FITTED_V1),
    #: The first version's `quick` setting.
    "quick-wide-view": Preset(
        name="quick-wide-view",
        world=WorldConfig(width=12, height=12, n_candidates=6),
        search=SearchConfig(horizon=4, t_max=200),
        trials=6,
    ),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None


# -- overrides from the command line (`--set SECTION.FIELD=VALUE`) --------------------------

#: Preset sections `--set` reaches; `trials` is a plain field.
SECTIONS = ("world", "sensor", "blur", "search", "vlm", "team", "backend", "planner", "engine3d")


def override_keys(section: str | None = None) -> tuple[str, ...]:
    """Every ``SECTION.FIELD`` key `--set` accepts (of one section, or all)."""
    base = Preset(name="keys")
    secs = SECTIONS if section is None else (section,)
    keys = [f"{s}.{f.name}" for s in secs for f in dataclasses.fields(getattr(base, s))]
    return (*keys, "trials") if section is None else tuple(keys)


def _annotation(section: str, name: str) -> str:
    cls = type(getattr(Preset(name="keys"), section))
    return str(next(f.type for f in dataclasses.fields(cls) if f.name == name))


def _parse_typed(text: str, annotation: str, key: str) -> Any:
    """Parse `text` as the field's annotated type (int, float, bool, str, X | None, cells)."""
    s = text.strip()
    kinds = [a.strip() for a in annotation.split("|")]
    if not s:  # blank: a forgotten value, not a quiet reset to the preset's default
        unset = " (or none to unset it)" if "None" in kinds else ""
        raise ConfigError(f"--set {key}= is blank: give a value{unset}")
    if "None" in kinds and s.lower() in ("none", "null"):
        return None
    kind = next(k for k in kinds if k != "None")
    try:
        if kind == "bool":
            if s.lower() in ("true", "1", "yes"):
                return True
            if s.lower() in ("false", "0", "no"):
                return False
            raise ValueError
        if kind == "int":
            return int(s)
        if kind == "float":
            x = float(s)
            if math.isfinite(x):
                return x
        if kind.startswith("tuple[tuple[int"):  # cells: "x,y;x,y;..."
            cells = [tuple(int(v) for v in c.split(",")) for c in s.split(";") if c.strip()]
            if not cells or any(len(c) != 2 for c in cells):
                raise ValueError
            return tuple(cells)
        if kind.startswith("tuple[int"):
            parts = [int(v) for v in s.replace("(", "").replace(")", "").split(",")]
            if len(parts) != 2:
                raise ValueError
            return tuple(parts)
        if kind == "str":
            return s
    except ValueError:
        raise ConfigError(f"--set {key}={text}: expected {annotation}") from None
    if kind == "float":
        raise ConfigError(f"--set {key}={text}: the value must be a finite number")
    raise ConfigError(f"--set {key}: a field of type {annotation} cannot be set here")


def parse_override(item: str) -> tuple[str, str, Any]:
    """``SECTION.FIELD=VALUE`` → (section, field, typed value); bad input raises ConfigError.

    The error for an unknown key lists that section's valid keys (or the sections).
    """
    key, sep, value = str(item).partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"--set {item!r}: write SECTION.FIELD=VALUE (e.g. sensor.radius=0)")
    if key == "trials":
        try:
            return "trials", "trials", int(value)
        except ValueError:
            raise ConfigError(f"--set trials={value}: expected an integer") from None
    section, dot, name = key.partition(".")
    if not dot or section not in SECTIONS:
        raise ConfigError(
            f"--set {key}: unknown section {section!r}; sections: {', '.join(SECTIONS)}, trials"
        )
    valid = override_keys(section)
    if key not in valid:
        raise ConfigError(f"--set {key}: unknown key; valid keys: {', '.join(valid)}")
    return section, name, _parse_typed(value, _annotation(section, name), key)


def apply_overrides(preset: Preset, items: Sequence[str]) -> Preset:
    """The preset with every ``SECTION.FIELD=VALUE`` of `items` applied (later ones win).

    Values are parsed by the field's type and checked by the dataclass, so an unknown key,
    a wrong type, NaN or an out-of-range value raises a one-line `ConfigError`.
    """
    sections: dict[str, dict[str, Any]] = {}
    for item in items:
        section, name, value = parse_override(item)
        if section == "trials":
            if value < 1:
                raise ConfigError("--set trials must be >= 1")
            sections["trials"] = value
        else:
            sections.setdefault(section, {})[name] = value
    return preset.with_overrides(**sections) if sections else preset
