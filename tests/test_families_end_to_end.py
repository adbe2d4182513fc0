"""Attribute families as data, end to end (issue 31): reproduce on five families, what each
backend may be asked, and the one-line refusals."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import vlmsearch.study.reproduce as rp
from vlmsearch.cli import main
from vlmsearch.study.reproduce import ReproduceSize
from vlmsearch.vlm.base import AttributeQuery, CapabilityError, attribute_queries
from vlmsearch.vlm.client.openai_backend import OpenAIBackend
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.interfaces import PAPER_INTERFACES
from vlmsearch.vlm.query import query_vlm
from vlmsearch.vlm.serve.server import ServerThread, create_app
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world.render import render

TINY = ReproduceSize(calibration_targets=60, interface_targets=6, trials=1, n_boot=20)
MATERIAL = """name = "five"
[color]
values = ["red", "blue", "green"]
[shape]
values = ["triangle", "circle", "square"]
[pattern]
values = ["solid", "striped", "checkerboard"]
[size]
values = ["small", "medium", "large"]
[material]
values = ["wooden", "metal", "plastic"]
"""


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("vlmsearch: error: ")
    return lines[0]


def test_reproduce_quick_runs_on_five_families(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Calibration, the six-interface study and the search study on paper5, with its report."""
    monkeypatch.setattr(rp, "QUICK", TINY)
    out = tmp_path / "r"
    argv = ["reproduce", "--quick", "--executor", "serial", "--no-progress", "--out", str(out)]
    assert main([*argv, "--set", "world.vocabulary=paper5"]) == 0
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "- size:" in report and "- outline:" in report  # a weight per family x bin
    capsys.readouterr()


@pytest.mark.parametrize("interface", PAPER_INTERFACES)
def test_every_interface_asks_and_reads_five_families(interface: str) -> None:
    vocab = get_vocabulary("paper5")
    attrs = attribute_queries(vocab)
    truth = {
        "color": "red",
        "shape": "square",
        "pattern": "solid",
        "size": "small",
        "outline": "black-rimmed",
    }
    image = render(truth, np.random.default_rng(0))
    res = query_vlm(EmbeddedVLM(profile="ideal"), interface, image, attrs, seed=1)
    assert res.error is None and res.distributions is not None
    assert set(res.distributions) == set(vocab.attribute_names)
    for fam in vocab:
        q = res.distributions[fam.name]
        assert q.shape == (fam.k,) and abs(float(q.sum()) - 1.0) < 1e-9
    # a sharp view: the embedded VLM reads the new families from the pixels
    assert vocab["size"].values[int(np.argmax(res.distributions["size"]))] == "small"
    assert vocab["outline"].values[int(np.argmax(res.distributions["outline"]))] == "black-rimmed"


def test_the_embedded_vlm_refuses_a_family_it_cannot_perceive() -> None:
    attrs = (
        AttributeQuery("color", ("red", "blue")),
        AttributeQuery("material", ("wood", "metal")),
    )
    image = render({"color": "red"}, np.random.default_rng(0))
    with pytest.raises(CapabilityError, match="cannot perceive attribute 'material'"):
        query_vlm(EmbeddedVLM(), "direct-score", image, attrs, seed=0)
    with pytest.raises(CapabilityError, match="cannot perceive shape 'pentagon'"):
        query_vlm(
            EmbeddedVLM(),
            "direct-score",
            image,
            (AttributeQuery("shape", ("circle", "pentagon")),),
            seed=0,
        )


@pytest.fixture
def server() -> Iterator[ServerThread]:
    srv = ServerThread(create_app(model_name="families-test")).start()
    yield srv
    srv.stop()


def test_a_real_vlm_is_asked_about_any_family_by_name_and_values(server: ServerThread) -> None:
    """The OpenAI-compatible path has no perception check: 'material' goes on the wire."""
    seen: list[str] = []
    backend = OpenAIBackend("families-test", base_url=server.base_url, max_retries=0)
    inner = backend.complete

    def spy(request):  # type: ignore[no-untyped-def]
        seen.append(request.prompt)
        return inner(request)

    backend.complete = spy  # type: ignore[method-assign]
    attrs = (
        AttributeQuery("color", ("red", "blue", "green")),
        AttributeQuery("material", ("wooden", "metal", "plastic")),
    )
    image = render({"color": "green"}, np.random.default_rng(0))
    res = query_vlm(backend, "direct-score", image, attrs, seed=0)
    assert res.distributions is not None and set(res.distributions) == {"color", "material"}
    assert any("material" in p and "wooden" in p and "plastic" in p for p in seen)


def test_cli_refuses_an_unperceivable_family_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    vocab = tmp_path / "five.toml"
    vocab.write_text(MATERIAL)
    out = tmp_path / "trace.jsonl"
    argv = ["episode", "--set", f"world.vocabulary={vocab}", "--trace", str(out), "--seed", "1"]
    assert main(argv) == 2
    line = _one_error_line(capsys)
    assert "cannot perceive attribute 'material'" in line and "--backend openai" in line
    assert not out.exists()
    assert main(["vlm", "parse", "a red wooden circle", "--vocabulary", str(vocab)]) == 0
    assert "material: wooden" in capsys.readouterr().out


def test_the_gymnasium_environment_passes_check_env_on_five_families() -> None:
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from vlmsearch.env.gym import TargetSearchEnv

    env = TargetSearchEnv(vocabulary="paper5")
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert set(obs) >= {"position", "detections", "views"}
