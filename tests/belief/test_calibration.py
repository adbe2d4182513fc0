from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vlmsearch.belief import SemanticBelief
from vlmsearch.belief.calibration import (
    AttributeAnswers,
    fit_calibration,
    fit_weight,
    quality_edges,
    temper,
    tempered_nll,
)
from vlmsearch.belief.calibration_format import (
    FORMAT_VERSION,
    Calibration,
    load_calibration,
    load_observation_model,
)
from vlmsearch.belief.observation_model import SemanticObservationModel
from vlmsearch.belief.semantic import EPS_Q
from vlmsearch.cli import main
from vlmsearch.errors import CalibrationError
from vlmsearch.study.calibration_study import run_calibration
from vlmsearch.vlm.base import Choice, VLMRequest, VLMResponse
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.world.attributes import DEFAULT_VOCABULARY, PAPER_VOCABULARY, parse_description

# -- the maths ---------------------------------------------------------------------------------


@given(
    st.lists(st.floats(0.0, 1.0), min_size=2, max_size=6).filter(lambda v: sum(v) > 0),
    st.floats(0.0, 1.0),
)
def test_temper_is_a_distribution_and_flattens(q: list[float], w: float) -> None:
    qa = np.asarray(q) / sum(q)
    t = temper(qa, w)
    assert t.sum() == pytest.approx(1.0)
    floored = np.maximum(qa, EPS_Q)
    np.testing.assert_allclose(temper(qa, 1.0), floored / floored.sum(), rtol=1e-9)
    np.testing.assert_allclose(temper(qa, 0.0), np.full(len(q), 1 / len(q)))
    # tempering never makes the top value more likely
    assert t.max() <= floored.max() / floored.sum() + 1e-12


def test_fit_weight_shrinks_overconfident_answers_only() -> None:
    rng = np.random.default_rng(0)
    n, k = 400, 3
    labels = rng.integers(0, k, n)
    # overconfident: always 95 % on a guess that is right only 60 % of the time
    guess = np.where(rng.random(n) < 0.6, labels, (labels + rng.integers(1, k, n)) % k)
    q = np.full((n, k), 0.025)
    q[np.arange(n), guess] = 0.95
    w = fit_weight(q, labels)
    assert 0.0 < w < 0.6
    assert tempered_nll(q, labels, w) < tempered_nll(q, labels, 1.0)
    # calibrated: 95 % on a guess right 95 % of the time -> keep the answer as it is
    guess = np.where(rng.random(n) < 0.95, labels, (labels + 1) % k)
    q = np.full((n, k), 0.025)
    q[np.arange(n), guess] = 0.95
    assert fit_weight(q, labels) == pytest.approx(1.0, abs=0.05)
    # pure noise -> ignore it; no data -> trust
    assert fit_weight(np.eye(k)[rng.integers(0, k, n)], labels) < 0.05
    assert fit_weight(np.zeros((0, k)), np.zeros(0, dtype=int)) == 1.0


def test_quality_edges_are_quantiles() -> None:
    q = np.linspace(0, 1, 101)
    np.testing.assert_allclose(quality_edges(q, 4), [0.25, 0.5, 0.75])
    assert quality_edges(q, 1).size == 0
    assert quality_edges(np.full(50, 0.3), 4).size == 0  # no spread: one bin
    e = quality_edges(np.r_[np.zeros(80), np.linspace(0.1, 1, 20)], 4)
    assert np.all(np.diff(e) > 0) and e.min() > 0


# -- fitting on synthetic answers --------------------------------------------------------------


def _synthetic(n: int, rng: np.random.Generator) -> dict[str, AttributeAnswers]:
    """color always right and sure; pattern overconfident and often wrong at low quality."""
    quality = rng.random(n)
    ids = tuple(f"calibration-{i:05d}" for i in range(n))
    out = {}
    for fam in PAPER_VOCABULARY:
        k = fam.k
        labels = rng.integers(0, k, n)
        sure = np.full(n, 0.995)
        p_right = np.where(quality < 0.5, 0.5, 0.98) if fam.name == "pattern" else sure
        guess = np.where(rng.random(n) < p_right, labels, (labels + 1) % k)
        q = np.full((n, k), 0.02)
        q[np.arange(n), guess] = 1 - 0.02 * (k - 1)
        out[fam.name] = AttributeAnswers(fam.name, fam.values, q, labels, quality, ids)
    return out


def test_weights_follow_reliability_on_synthetic_answers() -> None:
    rng = np.random.default_rng(1)
    answers = _synthetic(800, rng)
    cal = fit_calibration(answers, PAPER_VOCABULARY, interface="direct-score", n_bins=4)
    w = cal.weights()
    assert w["pattern"][0] < 0.5 and w["pattern"][1] < 0.5
    assert w["pattern"][0] < w["color"][-1] and w["color"][-1] > 0.9
    assert cal.weight("pattern", 0.1) < cal.weight("pattern", 0.9)
    assert cal.holdout_nll["pattern"]["after"] < cal.holdout_nll["pattern"]["before"]
    assert cal.holdout_nll["all"]["n"] == 3 * 200
    model = cal.observation_model
    assert model.source == "calibration" and model.interface == "direct-score"
    pm = model["pattern"]
    assert pm.answers.shape == (4, 3, 32, 3)
    assert pm.bin_probs.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(pm.bin_probs, 0.25, atol=0.01)


def test_representative_answers_are_observed_answers_of_that_bin_and_truth() -> None:
    rng = np.random.default_rng(2)
    answers = _synthetic(300, rng)
    cal = fit_calibration(answers, PAPER_VOCABULARY, interface="direct-score", n_samples=8)
    a = answers["pattern"]
    model = cal.observation_model["pattern"]
    bins = model.bin_of(a.quality)
    for b in range(model.n_bins):
        for v in range(3):
            pool = {tuple(np.round(x, 9)) for x in a.q[(bins == b) & (a.labels == v)]}
            for rep in model.answers[b, v]:
                assert tuple(np.round(rep, 9)) in pool


def test_reliability_plugs_into_semantic_belief() -> None:
    cal = fit_calibration(
        _synthetic(200, np.random.default_rng(3)), PAPER_VOCABULARY, interface="direct-score"
    )
    belief = SemanticBelief(
        PAPER_VOCABULARY, parse_description("red striped", PAPER_VOCABULARY), 5, cal.reliability
    )
    belief.update("c1", {"color": [0.8, 0.1, 0.1], "pattern": [0.1, 0.8, 0.1]}, quality=0.1)
    p = belief.fused("c1")
    assert p["color"][0] > p["pattern"][1]  # low-quality pattern evidence counts less


# -- on the embedded VLM -----------------------------------------------------------------------


class CertainVLM:
    """The ideal (failure-free) embedded VLM made overconfident: every Direct-Score answer puts
    10 on its best value and 0 on the rest, the way a chat model that never hedges answers."""

    name = "certain"

    def __init__(self) -> None:
        self.inner = EmbeddedVLM(profile="ideal")
        self.model = "certain-embedded"
        self.capabilities = self.inner.capabilities

    def complete(self, request: VLMRequest) -> VLMResponse:
        resp = self.inner.complete(request)
        data = json.loads(resp.choices[0].text)
        hard = {
            a: {v: (10 if s == max(scores.values()) else 0) for v, s in scores.items()}
            for a, scores in data.items()
        }
        return VLMResponse((Choice(json.dumps(hard)),), resp.model, resp.usage)


@pytest.fixture(scope="module")
def embedded_cal() -> Calibration:
    return run_calibration(EmbeddedVLM(), "direct-score", n_targets=120, seed=0)


@pytest.fixture(scope="module")
def embedded_cal_400() -> Calibration:
    """The plain embedded VLM (default "chat" profile) on 400 calibration targets (~1.5 s)."""
    return run_calibration(EmbeddedVLM(), "direct-score", n_targets=400, seed=0)


@pytest.fixture(scope="module")
def certain_cal() -> Calibration:
    return run_calibration(CertainVLM(), "direct-score", n_targets=120, seed=0)


def test_embedded_weights_lower_where_the_vlm_is_less_reliable(
    embedded_cal_400: Calibration,
) -> None:
    """The plain embedded VLM lapses into confident misreadings more often on blurrier views,
    so tempering must discount its low-quality answers more than its sharp ones.

    Checked beyond this seed: with 400 targets the pattern ordering holds for 19 of the
    calibration seeds 0-19, every other assertion for all 20.
    """
    cal = embedded_cal_400
    names = ("color", "shape", "pattern")
    low, high = 0.0, 10.0  # the lowest and the highest quality bin
    # least accurate on pattern at low image quality ...
    assert cal.reports["pattern"][0].accuracy < cal.reports["color"][-1].accuracy
    # ... where its answers count least: well below 1 in the blurriest bin, for every attribute
    for a in names:
        assert cal.weight(a, low) < 0.75, (a, cal.weights())
    assert cal.weight("pattern", low) < cal.weight("pattern", high), cal.weights()
    assert np.mean([cal.weight(a, low) for a in names]) < np.mean(
        [cal.weight(a, high) for a in names]
    )
    # tempering pays off on the held-out calibration targets
    d = cal.holdout_nll["all"]
    assert d["after"] < d["before"], cal.holdout_nll


def test_weights_discount_a_certain_vlm_at_low_quality_only(certain_cal: Calibration) -> None:
    """The failure-free perception made certain: low-quality pattern answers are discounted,
    sharp colour answers (always right) are kept as they are."""
    cal = certain_cal
    rep = cal.reports["pattern"][int(cal.observation_model["pattern"].bin_of(0.0))]
    assert rep.accuracy < cal.reports["color"][-1].accuracy
    assert cal.weight("pattern", 0.0) <= cal.weight("color", 10.0)
    for attr, d in cal.holdout_nll.items():
        assert d["after"] <= d["before"] + 1e-9, attr
    assert cal.weight("pattern", 0.0) < 0.7
    assert cal.weight("color", 1.0) == pytest.approx(1.0)
    d = cal.holdout_nll["pattern"]
    assert d["after"] < d["before"] - 0.1


def test_calibration_uses_image_quality_on_the_calibration_split(embedded_cal: Calibration) -> None:
    meta = embedded_cal.metadata
    assert meta["split"] == "calibration" and meta["n"] == 120
    assert meta["quality_measure"] == "vlmsearch.vlm.quality.image_quality"
    edges = embedded_cal.observation_model["color"].edges
    assert np.all((edges > 0) & (edges < 1)) and edges.size == 3
    assert meta["n_targets_holdout"] == 30


# -- the file ----------------------------------------------------------------------------------


def test_save_load_roundtrip(embedded_cal: Calibration, tmp_path: Path) -> None:
    path = tmp_path / "cal.json"
    embedded_cal.save(path)
    data = json.loads(path.read_text())
    for key in (
        "format_version",
        "vocabulary",
        "interface",
        "backend",
        "model",
        "seeds",
        "n",
        "created",
        "package_version",
        "holdout_nll",
        "observation_model",
        "bins",
    ):
        assert key in data, key
    assert data["format_version"] == FORMAT_VERSION
    assert data["vocabulary"]["families"]["color"] == ["red", "blue", "green"]
    back = load_calibration(path, vocabulary="paper", interface="direct-score")
    assert back.weights() == embedded_cal.weights()
    assert back.observation_model == embedded_cal.observation_model
    assert back.holdout_nll["all"]["before"] == pytest.approx(
        embedded_cal.holdout_nll["all"]["before"]
    )
    model = SemanticObservationModel.from_dict(data["observation_model"])
    model.check_vocabulary(PAPER_VOCABULARY)


def _write(path: Path, data: object) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_load_errors_are_one_line_calibration_errors(
    embedded_cal: Calibration, tmp_path: Path
) -> None:
    good = embedded_cal.to_dict()
    cases = {
        "missing": tmp_path / "nope.json",
        "corrupt": _write(tmp_path / "corrupt.json", '{"format": "vlmsearch.calib'),
        "not ours": _write(tmp_path / "other.json", {"hello": 1}),
        "version": _write(tmp_path / "v99.json", {**good, "format_version": 99}),
        "truncated fields": _write(
            tmp_path / "broken.json", {k: v for k, v in good.items() if k != "bins"}
        ),
        "list": _write(tmp_path / "list.json", [1, 2]),
    }
    for what, path in cases.items():
        with pytest.raises(CalibrationError) as exc:
            load_calibration(path)
        assert "\n" not in str(exc.value), what
    ok = _write(tmp_path / "ok.json", good)
    with pytest.raises(CalibrationError, match="vocabulary"):
        load_calibration(ok, vocabulary=DEFAULT_VOCABULARY)
    with pytest.raises(CalibrationError, match="interface"):
        load_calibration(ok, interface="verbal-top1")
    load_calibration(ok, vocabulary=PAPER_VOCABULARY, interface="direct-score")


def test_load_observation_model_reads_both_formats(
    embedded_cal: Calibration, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cal_path = _write(tmp_path / "cal.json", embedded_cal.to_dict())
    bare = _write(tmp_path / "model.json", embedded_cal.observation_model.to_dict())
    for path in (cal_path, bare):
        model = load_observation_model(path, "direct-score", "paper")
        assert model == embedded_cal.observation_model
    with pytest.raises(CalibrationError, match="interface"):
        load_observation_model(cal_path, "verbal-top1", "paper")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe not utf-8")
    for bad in (
        tmp_path / "nope.json",
        _write(tmp_path / "corrupt.json", "{"),
        tmp_path / "bin.json",
    ):
        with pytest.raises(CalibrationError) as exc:
            load_observation_model(bad, "direct-score", "paper")
        assert "\n" not in str(exc.value)
    # the CLI reports it in one line, exit 2
    assert main(["episode", "--calibration", str(cal_path), "--interface", "verbal-top1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vlmsearch: error:") and err.count("\n") == 1


# -- command line ------------------------------------------------------------------------------


def test_cli_calibrate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cal.json"
    args = ["calibrate", "--interface", "verbal-top1", "--n-targets", "40", "--out", str(out)]
    assert main([*args, "--no-progress", "--n-bins", "3"]) == 0
    printed = capsys.readouterr().out
    assert "held-out NLL" in printed and "pattern" in printed
    cal = load_calibration(out, vocabulary="paper", interface="verbal-top1")
    assert cal.observation_model["shape"].n_bins == 3


@pytest.mark.parametrize(
    "extra",
    [
        ["--interface", "mind-reading"],
        ["--interface", "direct-score,sampling"],
        ["--n-targets", "0"],
        ["--blur", "2"],
    ],
)
def test_cli_calibrate_bad_input_exits_2(
    extra: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["calibrate", "--out", str(tmp_path / "c.json"), "--no-progress", *extra]) == 2
    assert capsys.readouterr().err.startswith("vlmsearch: error:")


def test_cli_calibrate_unwritable_out_exits_2(tmp_path: Path) -> None:
    (tmp_path / "dir.json").mkdir()
    assert main(["calibrate", "--out", str(tmp_path / "dir.json"), "--n-targets", "3"]) == 2
    blocker = tmp_path / "f"
    blocker.write_text("x")
    assert main(["calibrate", "--out", str(blocker / "c.json"), "--n-targets", "3"]) == 2
