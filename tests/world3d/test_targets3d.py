"""3D study targets: crops of the 3D world as interface-study and calibration target sets."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from vlmsearch.errors import ConfigError
from vlmsearch.study.interface_answers import collect_answers, make_study_targets
from vlmsearch.study.targets import check_disjoint, make_target_set
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.embedded.perception3d import crop_quality
from vlmsearch.world.attributes import get_vocabulary
from vlmsearch.world3d.targets import render_crops

pytestmark = pytest.mark.filterwarnings("ignore")


def test_3d_target_sets(engine: ModuleType) -> None:
    vocab = get_vocabulary("3d")
    sets = make_study_targets(8, "3d", seed=3, world_engine="miniworld")
    assert list(sets) == ["sharp"]  # no blur in 3D, so no sharp twin
    ts = sets["sharp"]
    assert len(ts) == 8 and ts.engine == "miniworld" and ts.describe()["engine"] == "miniworld"
    for r in ts:
        assert r.image.shape == (64, 64, 3) and r.image.dtype == np.uint8
        vocab.validate(r.attribute_dict())
        assert r.quality == crop_quality(r.image)
        assert r.distance_m is not None and 0.0 < r.distance_m <= 6.0
    again = make_target_set(8, "3d", seed=3, world_engine="miniworld")
    assert again.image_hashes() == ts.image_hashes()
    cal = make_target_set(8, "3d", split="calibration", seed=3, world_engine="miniworld")
    check_disjoint(ts, cal)


def test_3d_targets_refuse_what_the_engine_cannot_show(engine: ModuleType) -> None:
    with pytest.raises(ConfigError, match="the 3D world shows color and kind") as exc:
        make_target_set(4, "paper", world_engine="miniworld")
    assert "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match="not blurred"):
        make_target_set(4, "3d", blur=0.5, world_engine="miniworld")
    with pytest.raises(ConfigError, match="cannot show kind 'teapot'"):
        render_crops(1, ("teapot",), ("red",), rng=np.random.default_rng(0))


def test_the_interface_study_runs_on_3d_targets(engine: ModuleType) -> None:
    ts = make_target_set(4, "3d", seed=1, world_engine="miniworld")
    table = collect_answers(EmbeddedVLM(), ["direct-score", "sampling"], ts, seed=0)
    assert len(table) == 4 * 2 * 2
    assert (table["error"] == "").all()
    for d in table["distribution"]:
        assert sum(d) == pytest.approx(1.0, abs=0.02)
    by_id = {r.target_id: r.quality for r in ts}
    assert all(q == by_id[t] for t, q in zip(table["target_id"], table["quality"], strict=True))
    assert table["correct"].mean() > 0.4


@pytest.mark.parametrize("command", ["interface", "calibrate"])
def test_cli_refuses_kind_in_the_grid_world_for_the_embedded_vlm(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vlmsearch.cli import main

    out = tmp_path / ("out.json" if command == "calibrate" else "out")
    assert main(["study", command, "--set", "world.vocabulary=3d", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "world.engine=miniworld" in err[0]
    assert not out.exists()


def test_a_served_vlm_gets_the_same_crops_over_the_openai_path(engine: ModuleType) -> None:
    from vlmsearch.vlm.client.openai_backend import OpenAIBackend
    from vlmsearch.vlm.serve.server import ServerThread, create_app

    ts = make_target_set(4, "3d", seed=2, world_engine="miniworld")
    itfs = ["direct-probability", "token-logprob"]
    local = collect_answers(EmbeddedVLM(), itfs, ts, seed=0)
    srv = ServerThread(create_app(model_name="w3d-test")).start()
    try:
        backend = OpenAIBackend("w3d-test", base_url=srv.base_url, max_retries=0)
        served = collect_answers(backend, itfs, ts, seed=0)
    finally:
        srv.stop()
    assert (served["error"] == "").all()
    assert list(served["predicted"]) == list(local["predicted"])
    # the answers, not their texts: a remote backend's declared capabilities shape the
    # requests (e.g. Token-Logprob's letters), not what the model reads from the crop
    for a, b in zip(served["distribution"], local["distribution"], strict=True):
        assert a == pytest.approx(b, abs=1e-6)
