from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vlmsearch.cli import main
from vlmsearch.errors import ConfigError
from vlmsearch.study.interface_answers import (
    ANSWER_COLUMNS,
    collect_answers,
    load_answers,
    make_study_targets,
    parse_interfaces,
)
from vlmsearch.study.interface_plan import plan_study
from vlmsearch.study.interface_study import InterfaceStudyResult, run_interface_study
from vlmsearch.study.metrics import compute_metrics
from vlmsearch.study.targets import make_target_set
from vlmsearch.vlm.base import Capabilities, CapabilityError, Choice, VLMRequest, VLMResponse
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.interfaces import interface_names

REQUIRED_METRIC_COLUMNS = {
    "interface",
    "attribute",
    "accuracy",
    "nll",
    "brier",
    "ece",
    "ece10",
    "fcr",
    "coverage",
    "n",
    "condition",
    "failures",
    "failure_rate",
    "accuracy_lo",
    "accuracy_hi",
    "nll_lo",
    "fcr_hi",
}


@pytest.fixture(scope="module")
def vlm() -> EmbeddedVLM:
    return EmbeddedVLM()


@pytest.fixture(scope="module")
def study(
    vlm: EmbeddedVLM, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, InterfaceStudyResult]:
    out = tmp_path_factory.mktemp("study")
    sets = make_study_targets(60, seed=1)
    res = run_interface_study(vlm, "all", sets, seed=1, n_boot=200, progress=False, out=out)
    return out, res


def test_writes_every_file_with_the_right_columns(study: tuple[Path, InterfaceStudyResult]) -> None:
    out, _ = study
    metrics = pd.read_csv(out / "metrics.csv")
    assert set(metrics.columns) >= REQUIRED_METRIC_COLUMNS
    assert set(metrics["condition"]) == {"blur-uniform", "sharp"}
    assert set(metrics["interface"]) == set(interface_names())
    assert set(metrics["attribute"]) == {"color", "shape", "pattern", "all"}
    assert len(metrics) == 2 * 6 * 4
    answers = load_answers(out)
    assert (out / "answers.parquet").exists()
    assert list(answers.columns) == list(ANSWER_COLUMNS)
    assert len(answers) == 2 * 60 * 6 * 3
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["n_targets"] == 60 and cfg["seed"] == 1
    assert cfg["interfaces"] == list(interface_names())
    assert cfg["conditions"] == ["blur-uniform", "sharp"]
    assert cfg["n_queries"] == 2 * 60 * 6
    png = (out / "interfaces.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    # per-answer record contents
    row = answers.iloc[0]
    assert row["target_id"].startswith("eval-")
    assert abs(sum(row["distribution"]) - 1) < 1e-9
    assert row["predicted"] in ("red", "blue", "green")  # the first attribute is colour
    assert 0.0 <= row["quality"] <= 1.0
    assert isinstance(json.loads(row["raw"]), list)


def test_metrics_agree_with_an_independent_recomputation(
    study: tuple[Path, InterfaceStudyResult],
) -> None:
    out, _ = study
    metrics = pd.read_csv(out / "metrics.csv")
    answers = load_answers(out)
    for _, m in metrics.iterrows():
        sub = answers[
            (answers["condition"] == m["condition"]) & (answers["interface"] == m["interface"])
        ]
        if m["attribute"] != "all":
            sub = sub[sub["attribute"] == m["attribute"]]
        ok = sub[sub["error"] == ""]
        k = max(len(d) for d in ok["distribution"])
        probs = np.array([list(d) + [0.0] * (k - len(d)) for d in ok["distribution"]])
        ref = compute_metrics(probs, ok["true_index"].to_numpy())
        for name in ("accuracy", "nll", "brier", "ece", "ece10", "coverage"):
            assert m[name] == pytest.approx(getattr(ref, name), abs=1e-12), (name, m.to_dict())
        if np.isnan(ref.fcr):
            assert np.isnan(m["fcr"])
        else:
            assert m["fcr"] == pytest.approx(ref.fcr)
        assert m["n"] == ref.n
        assert m["accuracy_lo"] <= m["accuracy"] + 1e-12 <= m["accuracy_hi"] + 2e-12
        # truth columns are consistent with the target set
        assert (ok["correct"] == (ok["predicted"] == ok["true_value"])).all()


def test_blur_hurts_and_sharp_twin_is_paired(study: tuple[Path, InterfaceStudyResult]) -> None:
    _, res = study
    a = res.answers
    blurred = a[a["condition"] == "blur-uniform"]
    sharp = a[a["condition"] == "sharp"]
    assert list(blurred["target_id"]) == list(sharp["target_id"])
    assert list(blurred["true_value"]) == list(sharp["true_value"])
    assert (sharp["blur"] == 0).all() and blurred["blur"].std() > 0.2
    assert sharp["quality"].mean() > blurred["quality"].mean()
    pooled = res.pooled().set_index(["condition", "interface"])
    for itf in interface_names():
        assert (
            pooled.loc[("sharp", itf), "accuracy"] >= pooled.loc[("blur-uniform", itf), "accuracy"]
        )


class FlakyBackend:
    """The embedded VLM, except that it refuses about a third of the images (by image hash)."""

    name = "flaky"

    def __init__(self) -> None:
        self.inner = EmbeddedVLM()
        self.model = "flaky-embedded"
        self.capabilities = self.inner.capabilities

    @staticmethod
    def refuses(image: np.ndarray) -> bool:
        return hashlib.sha256(image.tobytes()).digest()[0] % 3 == 0

    def complete(self, request: VLMRequest) -> VLMResponse:
        if self.refuses(request.image):
            n = request.sampling.n
            return VLMResponse(
                tuple(Choice("I'm sorry, I cannot help.") for _ in range(n)), self.model
            )
        return self.inner.complete(request)


def test_failed_answers_are_counted_not_dropped(tmp_path: Path) -> None:
    targets = make_target_set(45, seed=3)
    n_refused = sum(FlakyBackend.refuses(r.image) for r in targets)
    assert 5 < n_refused < 40
    res = run_interface_study(
        FlakyBackend(),
        ["direct-score", "sampling", "token-logprob"],
        targets,
        n_boot=50,
        progress=False,
        out=tmp_path,
        figure=False,
    )
    failed = res.answers[res.answers["error"] != ""]
    assert set(failed[failed["interface"] != "token-logprob"]["error"]) == {"RefusalError"}
    # a refusal without token log-probabilities is a schema error for token-logprob
    assert set(failed[failed["interface"] == "token-logprob"]["error"]) <= {
        "RefusalError",
        "SchemaError",
    }
    assert (failed["error_message"] != "").all()
    assert failed["distribution"].isna().all() and failed["confidence"].isna().all()
    m = res.metrics
    for _, row in m.iterrows():
        per_attr = 1 if row["attribute"] != "all" else 3
        assert row["failures"] == n_refused * per_attr
        assert row["n"] == (45 - n_refused) * per_attr
        assert row["failure_rate"] == pytest.approx(n_refused / 45)
    assert res.config["n_failed_answers"] == len(failed) == 3 * 3 * n_refused
    csv = pd.read_csv(tmp_path / "metrics.csv")
    assert (csv["failures"] > 0).all()


def test_all_failures_give_nan_metrics_not_a_crash() -> None:
    class Refuser(FlakyBackend):
        @staticmethod
        def refuses(image: np.ndarray) -> bool:
            return True

    res = run_interface_study(Refuser(), ["direct-score"], make_target_set(5), progress=False)
    pooled = res.pooled().iloc[0]
    assert pooled["n"] == 0 and pooled["failures"] == 15 and np.isnan(pooled["accuracy"])
    res.table()  # renders


def test_seeded_deterministic_and_worker_independent(vlm: EmbeddedVLM) -> None:
    targets = make_target_set(20, seed=4)
    itfs = ["sampling", "token-logprob"]
    a = collect_answers(vlm, itfs, targets, seed=7)
    b = collect_answers(EmbeddedVLM(), itfs, targets, seed=7, workers=2)
    c = collect_answers(vlm, itfs, targets, seed=8)
    cols = ["target_id", "interface", "attribute", "raw", "predicted"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert list(a["distribution"]) == list(b["distribution"])
    assert list(a["raw"]) != list(c["raw"])  # sampling draws depend on the seed
    # interface order does not change an interface's answers
    d = collect_answers(vlm, list(reversed(itfs)), targets, seed=7)
    key = ["target_id", "interface", "attribute"]
    pd.testing.assert_frame_equal(
        a.sort_values(key)[cols].reset_index(drop=True),
        d.sort_values(key)[cols].reset_index(drop=True),
    )


def test_cache_replays_identically(vlm: EmbeddedVLM, tmp_path: Path) -> None:
    targets = make_target_set(10, seed=5)
    cache = tmp_path / "responses.sqlite"
    first = run_interface_study(vlm, ["direct-score"], targets, cache=cache, progress=False)
    again = run_interface_study(vlm, ["direct-score"], targets, cache=cache, progress=False)
    assert first.config["cached_queries"] == 0
    assert again.config["cached_queries"] == again.config["n_queries"] == 10
    pd.testing.assert_frame_equal(first.metrics, again.metrics)


def test_capability_is_checked_before_any_query(tmp_path: Path) -> None:
    class NoLogprobs(FlakyBackend):
        def __init__(self) -> None:
            super().__init__()
            self.capabilities = Capabilities(json_schema=True)
            self.calls = 0

        def complete(self, request: VLMRequest) -> VLMResponse:
            self.calls += 1
            return super().complete(request)

    be = NoLogprobs()
    with pytest.raises(CapabilityError):
        run_interface_study(
            be, ["direct-score", "token-logprob"], make_target_set(3), progress=False
        )
    assert be.calls == 0


def test_answers_fall_back_to_csv_without_pyarrow(
    vlm: EmbeddedVLM, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    res = run_interface_study(
        FlakyBackend(), ["direct-score"], make_target_set(12), progress=False, n_boot=20
    )
    monkeypatch.setitem(__import__("sys").modules, "pyarrow", None)  # import now fails
    with pytest.warns(RuntimeWarning, match="answers go to answers.csv"):  # said, not silent
        paths = res.save(tmp_path, figure=False)
    assert paths["answers"].name == "answers.csv" and not (tmp_path / "answers.parquet").exists()
    monkeypatch.undo()  # pandas itself may use pyarrow to read
    back = load_answers(tmp_path)
    assert list(back["error"]) == list(res.answers["error"])
    for a, b in zip(back["distribution"], res.answers["distribution"], strict=True):
        assert (a is None and b is None) or np.allclose(a, b)


def test_parse_interfaces() -> None:
    assert parse_interfaces("all") == interface_names()
    assert parse_interfaces(" direct-score, sampling ,direct-score") == ("direct-score", "sampling")
    for bad in ("", "direct-score,nope", "all,sampling"):
        with pytest.raises(ConfigError):
            parse_interfaces(bad)


def test_plan_counts_requests_and_prices_a_paid_backend(vlm: EmbeddedVLM) -> None:
    sets = make_study_targets(10)
    plan = plan_study(vlm, list(interface_names()), sets)
    assert plan.n_queries == 2 * 10 * 6
    # token-logprob asks one attribute per request; the rest one request per target
    assert plan.per_interface["token-logprob"] == 3 * 20
    assert plan.per_interface["direct-score"] == 20
    assert plan.cost_usd == 0.0

    @dataclasses.dataclass
    class Priced:
        name: str = "openai"
        model: str = "gpt-4o-mini"
        capabilities: Capabilities = vlm.capabilities

        def estimate_cost(self, n: int, p: int, c: int) -> float:
            return n * (p * 0.15 + c * 0.6) / 1e6

    paid = plan_study(Priced(), ["direct-score"], sets)
    assert paid.prompt_tokens > 20 * 2833 and paid.cost_usd > 0
    assert "estimated cost ~$" in paid.describe()


# -- command line ------------------------------------------------------------------------------


def test_cli_interface_study(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "is"
    args = ["interface-study", "--n-targets", "12", "--out", str(out), "--no-progress"]
    assert main([*args, "--interfaces", "direct-score,verbal-topk", "--n-boot", "50"]) == 0
    for f in ("metrics.csv", "answers.parquet", "config.json", "interfaces.png"):
        assert (out / f).exists(), f
    printed = capsys.readouterr().out
    assert "verbal-topk" in printed and "blur-uniform" in printed
    assert main(["interface-study", "--help"]) == 0
    assert main(["calibrate", "--help"]) == 0
    assert main(["--help"]) == 0
    helptext = capsys.readouterr().out
    assert "interface-study" in helptext and "calibrate" in helptext


def test_cli_sharp_only(tmp_path: Path) -> None:
    out = tmp_path / "sharp"
    args = ["interface-study", "--n-targets", "6", "--out", str(out), "--blur", "sharp"]
    assert main([*args, "--interfaces", "direct-score", "--no-progress", "--n-boot", "20"]) == 0
    assert set(pd.read_csv(out / "metrics.csv")["condition"]) == {"sharp"}


@pytest.mark.parametrize(
    "extra",
    [
        ["--interfaces", "direct-score,telepathy"],
        ["--n-targets", "0"],
        ["--n-targets", "-5"],
        ["--blur", "foggy"],
        ["--blur", "1.5"],
        ["--backend", "carrier-pigeon"],
    ],
)
def test_cli_bad_input_exits_2(
    extra: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["interface-study", "--out", str(tmp_path / "x"), "--no-progress", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vlmsearch: error:") and err.count("\n") == 1


def test_cli_unwritable_out_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["interface-study", "--out", str(blocker / "sub"), "--n-targets", "2"]) == 2
    assert main(["interface-study", "--out", str(blocker), "--n-targets", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("vlmsearch: error:") == 2


def test_cli_openai_backend_asks_before_sending(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("openai")
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setattr("sys.stdin", io.StringIO("n\n"))
    out = tmp_path / "declined"
    args = ["interface-study", "--backend", "openai", "--base-url", "http://127.0.0.1:9/v1"]
    assert main([*args, "--out", str(out), "--n-targets", "3", "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert "queries" in err and "requests" in err
    assert not (out / "metrics.csv").exists()


def test_cli_openai_backend_over_http_matches_embedded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--backend openai` against `vlmsearch serve`'s app: same answers as in-process."""
    pytest.importorskip("openai")
    pytest.importorskip("uvicorn")
    from vlmsearch.vlm.serve.server import ServerThread, create_app

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    # the served embedded VLM has the default profile: compare against a preset without a
    # vlm section (the fitted `paper` preset changes its failure constants)
    common = [
        "--preset",
        "wide-view",
        "--n-targets",
        "8",
        "--interfaces",
        "direct-score,token-logprob",
    ]
    common += ["--no-progress"]
    common += ["--no-sharp-twin", "--n-boot", "20", "--seed", "2"]
    with ServerThread(create_app()) as srv:
        remote = tmp_path / "remote"
        args = ["interface-study", "--backend", "openai", "--base-url", srv.base_url, "--yes"]
        args += ["--model", "embedded-pixel-v2"]  # the served model (another name is a 404)
        assert main([*args, "--out", str(remote), *common]) == 0
    local = tmp_path / "local"
    assert main(["interface-study", "--out", str(local), *common]) == 0
    a, b = load_answers(remote), load_answers(local)
    assert list(a["predicted"]) == list(b["predicted"])
    np.testing.assert_allclose(
        np.array(list(a["distribution"])), np.array(list(b["distribution"])), atol=1e-6
    )
    assert (remote / "responses.sqlite").exists()  # remote studies cache by default
    cfg = json.loads((remote / "config.json").read_text())
    assert cfg["backend"] == "openai" and "api_key" not in json.dumps(cfg).lower()


def test_split_modules_are_the_one_home_of_their_names() -> None:
    # issue 26: the study module no longer re-exports what its split modules define
    import vlmsearch.study.interface_answers as answers
    import vlmsearch.study.interface_metrics as metrics
    import vlmsearch.study.interface_plan as plan
    import vlmsearch.study.interface_study as study
    from vlmsearch.vlm import pricing

    for module, name in [
        (answers, "collect_answers"),
        (answers, "ANSWER_COLUMNS"),
        (metrics, "summarize_answers"),
        (plan, "plan_study"),
        (plan, "StudyPlan"),
        (pricing, "IMAGE_PROMPT_TOKENS"),
    ]:
        assert name in module.__all__ and name not in study.__all__
    assert set(study.__all__) <= set(dir(study))
