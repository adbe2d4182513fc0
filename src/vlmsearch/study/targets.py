"""Seeded synthetic target sets for the interface study and the calibration (paper §V-A).

A target set is `n` rendered objects that cycle through every attribute combination of a
vocabulary in shuffled order, each viewed once through `degrade` at a blur level drawn from
a documented distribution. The evaluation and calibration splits never share an image.

Seeding (Gymnasium style, one seed spawns the rest): the root is
``SeedSequence(seed, spawn_key=(SPLIT_KEYS[split],))``, so the two splits of one seed are
independent streams; its children drive (0) the combination order, (1) the blur levels,
(2) rendering and camera noise and, with ``appearance_jitter`` > 0, (3) each target's
persistent appearance (`render.draw_style`), so a jitter-0 set is what it was before styles
existed and a styled set shows the same poses and noise. Because the blur stream is
separate, the same seed and split with ``blur="sharp"`` gives the *same objects in the same
poses*, only not blurred — the paired sharp twin the interface study uses as its sharp
condition.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vlmsearch.errors import ConfigError
from vlmsearch.util import image_digest
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.render import DEFAULT_STYLE, Style, degrade, draw_style, render
from vlmsearch.world.vocabulary import Vocabulary

__all__ = [
    "DEFAULT_N_TARGETS",
    "SPLIT_KEYS",
    "BlurSpec",
    "Split",
    "TargetRecord",
    "TargetSet",
    "blur_label",
    "check_disjoint",
    "combination_counts",
    "image_hash",
    "make_target_set",
    "make_target_set_3d",
]

#: The paper's interface-study size (§V-A).
DEFAULT_N_TARGETS = 500

Split = Literal["eval", "calibration"]
#: "uniform": blur ~ Uniform[0, 1] (the paper's search setting, every query blurred at
#: 0-100 %); "sharp": blur 0 (camera noise only); a float: that blur level for every target.
BlurSpec = Literal["uniform", "sharp"] | float

#: Spawn key of each split under the root seed; distinct keys give independent streams.
SPLIT_KEYS: dict[str, int] = {"eval": 0, "calibration": 1}


#: SHA-256 (hex) of an image's shape, dtype and pixel bytes: identical views hash the same.
#: The package's one image digest (`vlmsearch.util.image_digest`), under its old name.
image_hash = image_digest


@dataclass(frozen=True, eq=False)
class TargetRecord:
    """One synthetic target view: its truth (for scoring only) and the image the VLM sees."""

    target_id: str
    attributes: tuple[tuple[str, str], ...]
    blur: float
    image: np.ndarray
    #: The object's persistent appearance (hue turn in degrees, size factor).
    style: Style = DEFAULT_STYLE
    #: A 3D target's crop quality (`perception3d.crop_quality`) and its distance from the
    #: camera in metres (for analysis only); None for a 2D view, whose quality is
    #: `image_quality` of its pixels.
    quality: float | None = None
    distance_m: float | None = None

    def attribute_dict(self) -> dict[str, str]:
        return dict(self.attributes)

    @property
    def image_hash(self) -> str:
        return image_hash(self.image)


@dataclass(frozen=True, eq=False)
class TargetSet:
    """An ordered, seeded set of target views of one split."""

    vocabulary: Vocabulary
    split: str
    seed: int
    blur: str
    image_size: int
    records: tuple[TargetRecord, ...]
    appearance_jitter: float = 0.0
    #: "grid" (2D renders) or "miniworld" (first-person crops, `make_target_set_3d`).
    engine: str = "grid"

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[TargetRecord]:
        return iter(self.records)

    def __getitem__(self, i: int) -> TargetRecord:
        return self.records[i]

    def image_hashes(self) -> set[str]:
        return {r.image_hash for r in self.records}

    def subset(self, indices: Sequence[int]) -> TargetSet:
        """The same set restricted to `indices` (in that order)."""
        return TargetSet(
            self.vocabulary,
            self.split,
            self.seed,
            self.blur,
            self.image_size,
            tuple(self.records[i] for i in indices),
            self.appearance_jitter,
            self.engine,
        )

    def describe(self) -> dict[str, object]:
        """JSON-ready summary (no images) for config files (the jitter only when > 0)."""
        out: dict[str, object] = {
            "split": self.split,
            "seed": self.seed,
            "blur": self.blur,
            "n": len(self),
            "image_size": self.image_size,
            "vocabulary": self.vocabulary.to_dict(),
        }
        if self.appearance_jitter > 0.0:
            out["appearance_jitter"] = self.appearance_jitter
        if self.engine != "grid":
            out["engine"] = self.engine
        return out


def blur_label(blur: BlurSpec) -> str:
    """Canonical text of a blur spec: "uniform", "sharp" or e.g. "0.5"."""
    if isinstance(blur, str):
        if blur not in ("uniform", "sharp"):
            raise ConfigError(f"blur must be 'uniform', 'sharp' or a level in [0, 1], got {blur!r}")
        return blur
    level = float(blur)
    if not (0.0 <= level <= 1.0):
        raise ConfigError(f"blur level must be in [0, 1], got {blur!r}")
    return "sharp" if level == 0.0 else f"{level:g}"


def _blur_levels(label: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if label == "uniform":
        return rng.uniform(0.0, 1.0, size=n)
    if label == "sharp":
        return np.zeros(n)
    return np.full(n, float(label))


def _balanced_combinations(
    vocabulary: Vocabulary, n: int, rng: np.random.Generator
) -> list[tuple[str, ...]]:
    """n combinations: consecutive shuffled passes over all of them (counts differ by <= 1)."""
    combos = list(itertools.product(*(f.values for f in vocabulary)))
    out: list[tuple[str, ...]] = []
    while len(out) < n:
        out.extend(combos[i] for i in rng.permutation(len(combos)))
    return out[:n]


def make_target_set(
    n: int = DEFAULT_N_TARGETS,
    vocabulary: Vocabulary | str = "paper",
    split: Split = "eval",
    seed: int = 0,
    blur: BlurSpec = "uniform",
    image_size: int = 64,
    appearance_jitter: float = 0.0,
    world_engine: str = "grid",
) -> TargetSet:
    """Render `n` seeded targets of `split` spanning the attribute combinations.

    `world_engine` "miniworld" gives first-person crops of the 3D world instead
    (`make_target_set_3d`); the default, "grid", the 2D views described here.

    Combinations come in shuffled passes over the full product of the vocabulary, so with
    n >= n_combinations every combination appears and counts differ by at most one. Each
    view is `render` (seeded pose/pattern-phase jitter) then `degrade` at its blur level
    (`blur_label`: Uniform[0, 1] by default; blur 0 still adds the sensor noise). Target ids
    are ``"{split}-{i:05d}"``. With `appearance_jitter` in (0, 1] each target is its own
    object with a persistent style (`render.draw_style`, hue turn and size factor, from a
    stream of its own): the same poses and noise as at jitter 0, in slightly different
    colours and sizes. Same arguments, same pixels.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ConfigError(f"number of targets must be a positive integer, got {n!r}")
    if split not in SPLIT_KEYS:
        raise ConfigError(f"split must be one of {', '.join(SPLIT_KEYS)}, got {split!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"seed must be a nonnegative integer, got {seed!r}")
    if not 16 <= int(image_size) <= 512:
        raise ConfigError("image_size must be in [16, 512]")
    jitter = float(appearance_jitter)
    if not 0.0 <= jitter <= 1.0:
        raise ConfigError(f"appearance_jitter must be in [0, 1], got {appearance_jitter!r}")
    vocab = get_vocabulary(vocabulary) if isinstance(vocabulary, str) else vocabulary
    label = blur_label(blur)
    if world_engine == "miniworld":
        return make_target_set_3d(
            int(n), vocab, split=split, seed=int(seed), blur=label, image_size=int(image_size),
            appearance_jitter=jitter,
        )  # fmt: skip
    if world_engine != "grid":
        raise ConfigError(f"world engine must be 'grid' or 'miniworld', got {world_engine!r}")
    root = np.random.SeedSequence(int(seed), spawn_key=(SPLIT_KEYS[split],))
    # spawn(4)'s first three children are spawn(3)'s: the style stream moves nothing else
    order_ss, blur_ss, image_ss, style_ss = root.spawn(4)
    combos = _balanced_combinations(vocab, int(n), np.random.default_rng(order_ss))
    levels = _blur_levels(label, int(n), np.random.default_rng(blur_ss))
    # One image stream per target: target i's pixels do not depend on n or on the blur.
    image_rngs = [np.random.default_rng(s) for s in image_ss.spawn(int(n))]
    styles = (
        [draw_style(jitter, np.random.default_rng(s)) for s in style_ss.spawn(int(n))]
        if jitter > 0.0
        else [DEFAULT_STYLE] * int(n)
    )
    names = vocab.attribute_names
    records = []
    for i, (values, level, rng, style) in enumerate(
        zip(combos, levels, image_rngs, styles, strict=True)
    ):
        attrs = tuple(zip(names, values, strict=True))
        clean = render(dict(attrs), rng, size=int(image_size), style=style)
        # `degrade` draws the same noise whatever the level, so the sharp twin (blur 0) and
        # the blurred view share render and sensor noise and differ only by the blur.
        view = degrade(clean, float(level), rng)
        records.append(TargetRecord(f"{split}-{i:05d}", attrs, float(level), view, style))
    return TargetSet(vocab, split, int(seed), label, int(image_size), tuple(records), jitter)


def check_disjoint(a: TargetSet, b: TargetSet) -> None:
    """Raise `ConfigError` if two target sets share a target id or an image (by hash)."""
    ids = {r.target_id for r in a} & {r.target_id for r in b}
    if ids:
        raise ConfigError(f"target sets share {len(ids)} target id(s), e.g. {min(ids)}")
    shared = a.image_hashes() & b.image_hashes()
    if shared:
        raise ConfigError(f"target sets share {len(shared)} image(s)")


def combination_counts(targets: TargetSet) -> Mapping[tuple[str, ...], int]:
    """How often each attribute combination occurs (for balance checks and reports)."""
    counts: dict[tuple[str, ...], int] = {}
    for r in targets:
        key = tuple(v for _, v in r.attributes)
        counts[key] = counts.get(key, 0) + 1
    return counts


def make_target_set_3d(
    n: int,
    vocabulary: Vocabulary,
    *,
    split: Split = "eval",
    seed: int = 0,
    blur: str = "uniform",
    image_size: int = 64,
    appearance_jitter: float = 0.0,
) -> TargetSet:
    """`n` first-person crops of the 3D world (`world3d.targets.render_crops`) as a target set.

    The vocabulary's families must be `kind` and, optionally, `color` (the 3d vocabulary),
    with values the 3D engine shows; without `color` the objects take the 3d vocabulary's
    colours. Candidates cycle through every combination in shuffled order, in open 8 x 8
    rooms; the robot stands at random cells and every detection within 6 m is a target
    (so distances run from about 0.5 to 6 m). The crops carry no simulated blur: the set's
    label is "sharp" (so no sharp twin is made), `blur` "uniform" or "sharp" are accepted as
    the preset's default and a blur level is refused; a far object's crop, upsampled from a
    few pixels, is what degrades. `appearance_jitter` is not applied (MiniWorld draws every
    object flat in its colour's exact sRGB) and the set records 0. Each record keeps its quality
    (`perception3d.crop_quality`, the score calibration bins) and distance. Seeding: the
    split's root ``SeedSequence(seed, spawn_key=(SPLIT_KEYS[split],))``, as for 2D sets, so
    the two splits never share a scene; the embedded VLM's reference split uses its own
    seed. Raises `ConfigError` (one line) for a vocabulary the 3D engine cannot show.
    """
    from vlmsearch.vlm.embedded.perception3d import COLOURS_3D, crop_quality
    from vlmsearch.world3d.targets import CropSetConfig, render_crops

    names = vocabulary.attribute_names
    if "kind" not in names or not set(names) <= {"kind", "color"}:
        raise ConfigError(
            f"the 3D world shows color and kind; vocabulary {vocabulary.name!r} has "
            f"{', '.join(names)} (use --set world.vocabulary=3d)"
        )
    if blur not in ("uniform", "sharp"):
        raise ConfigError(
            f"blur {blur}: 3D crops are not blurred (their quality falls with distance); "
            "leave blur at the preset's range"
        )
    kinds = vocabulary["kind"].values
    colours = vocabulary["color"].values if "color" in names else COLOURS_3D
    root = np.random.SeedSequence(int(seed), spawn_key=(SPLIT_KEYS[split],))
    crops = render_crops(
        n, kinds, colours, rng=np.random.default_rng(root),
        config=CropSetConfig(image_size=image_size),
    )  # fmt: skip
    records = []
    for i, c in enumerate(crops):
        truth = {"kind": c.kind, "color": c.colour}
        attrs = tuple((name, truth[name]) for name in names)
        records.append(
            TargetRecord(
                f"{split}-{i:05d}",
                attrs,
                0.0,
                c.image,
                quality=crop_quality(c.image),
                distance_m=c.distance_m,
            )
        )
    return TargetSet(
        vocabulary, split, int(seed), "sharp", int(image_size), tuple(records), 0.0, "miniworld"
    )
