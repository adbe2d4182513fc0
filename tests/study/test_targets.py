from __future__ import annotations

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.study.targets import (
    DEFAULT_N_TARGETS,
    blur_label,
    check_disjoint,
    combination_counts,
    make_target_set,
)
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY


def test_default_size_is_the_papers() -> None:
    assert DEFAULT_N_TARGETS == 500


def test_same_seed_same_set_other_seed_other_set() -> None:
    a = make_target_set(60, split="eval", seed=3)
    b = make_target_set(60, split="eval", seed=3)
    c = make_target_set(60, split="eval", seed=4)
    assert [r.attributes for r in a] == [r.attributes for r in b]
    assert [r.blur for r in a] == [r.blur for r in b]
    assert all(np.array_equal(x.image, y.image) for x, y in zip(a, b, strict=True))
    assert a.image_hashes() == b.image_hashes()
    assert not a.image_hashes() & c.image_hashes()


@pytest.mark.parametrize("vocab", [PAPER_VOCABULARY, DEFAULT_VOCABULARY])
def test_balanced_over_all_combinations(vocab) -> None:  # type: ignore[no-untyped-def]
    n_comb = vocab.n_combinations()
    n = n_comb + n_comb // 2 + 1
    ts = make_target_set(n, vocabulary=vocab, seed=1, blur="sharp", image_size=32)
    counts = combination_counts(ts)
    assert len(counts) == n_comb
    assert max(counts.values()) - min(counts.values()) <= 1
    for r in ts:
        vocab.validate(r.attribute_dict())
    # shuffled, not in product order
    first = [tuple(v for _, v in r.attributes) for r in ts.records[:n_comb]]
    assert first != sorted(first)


def test_calibration_split_never_overlaps_eval() -> None:
    ev = make_target_set(120, split="eval", seed=0)
    cal = make_target_set(120, split="calibration", seed=0)
    check_disjoint(ev, cal)
    assert not ev.image_hashes() & cal.image_hashes()
    assert all(r.target_id.startswith("eval-") for r in ev)
    assert all(r.target_id.startswith("calibration-") for r in cal)
    # the streams differ, not just the ids
    assert [r.attributes for r in ev] != [r.attributes for r in cal]
    with pytest.raises(ConfigError):
        check_disjoint(ev, ev.subset([0, 1]))


def test_blur_distributions() -> None:
    u = make_target_set(200, seed=2)
    levels = np.array([r.blur for r in u])
    assert levels.min() >= 0.0 and levels.max() <= 1.0 and levels.std() > 0.2
    assert u.blur == "uniform"
    s = make_target_set(20, seed=2, blur="sharp")
    assert all(r.blur == 0.0 for r in s)
    f = make_target_set(20, seed=2, blur=0.5)
    assert all(r.blur == 0.5 for r in f) and f.blur == "0.5"
    assert blur_label(0.0) == "sharp"


def test_sharp_twin_shares_objects_and_poses() -> None:
    blurred = make_target_set(30, seed=5, blur="uniform")
    sharp = make_target_set(30, seed=5, blur="sharp")
    assert [r.attributes for r in blurred] == [r.attributes for r in sharp]

    # a blurred view is close to its twin on average (same pose), far from other targets
    def dist(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.abs(a.astype(int) - b).mean())

    same = np.mean([dist(a.image, b.image) for a, b in zip(blurred, sharp, strict=True)])
    shifted = zip(blurred, sharp.records[1:], strict=False)
    other = np.mean([dist(a.image, b.image) for a, b in shifted])
    assert same < other


def test_prefix_stability() -> None:
    """Target i does not depend on n (so a larger study extends a smaller one)."""
    small = make_target_set(27, seed=9)
    big = make_target_set(60, seed=9)
    for a, b in zip(small, big, strict=False):
        assert a.attributes == b.attributes and a.blur == b.blur
        assert np.array_equal(a.image, b.image)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n": 0},
        {"n": -3},
        {"n": 2.5},
        {"n": 10, "split": "test"},
        {"n": 10, "blur": "foggy"},
        {"n": 10, "blur": 1.5},
        {"n": 10, "seed": -1},
        {"n": 10, "image_size": 8},
    ],
)
def test_bad_arguments(kwargs) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError):
        make_target_set(**kwargs)


def test_image_hash_is_the_package_image_digest() -> None:
    import hashlib

    from vlmsearch.study.targets import image_hash
    from vlmsearch.util import image_digest

    assert image_hash is image_digest
    view = make_target_set(1, seed=5)[0].image
    want = hashlib.sha256(repr((view.shape, str(view.dtype))).encode())
    want.update(view.tobytes())
    assert image_hash(view) == want.hexdigest() == make_target_set(1, seed=5)[0].image_hash
    # layout does not matter: a Fortran-ordered copy of the same pixels hashes the same
    assert image_hash(np.asfortranarray(view)) == want.hexdigest()


#: SHA-256 of the 30 images of make_target_set(30, seed=11) before styles existed.
UNSTYLED_TARGETS_DIGEST = "a0dde7dfab7aa37333526d1d4cb636492c368d38d221769bcfa121b974c9d071"


def test_jitter_zero_targets_are_bit_identical_to_before_styles() -> None:
    import hashlib

    for ts in (make_target_set(30, seed=11), make_target_set(30, seed=11, appearance_jitter=0)):
        h = hashlib.sha256()
        for r in ts:
            h.update(r.image.tobytes())
        assert h.hexdigest() == UNSTYLED_TARGETS_DIGEST
        assert all(r.style == (0.0, 1.0) for r in ts)
        assert "appearance_jitter" not in ts.describe()


def test_styled_targets_keep_objects_poses_and_blur_but_each_its_own_look() -> None:
    plain = make_target_set(40, seed=4)
    styled = make_target_set(40, seed=4, appearance_jitter=0.5)
    assert [r.attributes for r in styled] == [r.attributes for r in plain]
    assert [r.blur for r in styled] == [r.blur for r in plain]
    assert not styled.image_hashes() & plain.image_hashes()
    styles = [r.style for r in styled]
    assert len(set(styles)) == len(styles)
    assert styled.describe()["appearance_jitter"] == 0.5
    assert styled.subset([1, 2]).appearance_jitter == 0.5
    # target i's style does not depend on n, and the same arguments give the same pixels
    small = make_target_set(10, seed=4, appearance_jitter=0.5)
    assert [r.style for r in small] == styles[:10]
    assert small.image_hashes() <= styled.image_hashes()
    with pytest.raises(ConfigError):
        make_target_set(5, appearance_jitter=1.5)
