"""The study commands share their options (issue 26): one spelling each, old ones hidden."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
import typer

from vlmsearch.cli import COMMANDS, Group, app, main

COMMON = ("--preset", "--set", "--trials", "--seed", "--conditions", "--out", "--backend",
          "--model", "--base-url", "--capabilities", "--executor", "--workers",
          "--concurrency", "--save-traces")  # fmt: skip

#: What each study lacks of `COMMON`, and why; a study that gains one updates this table.
LACKS = {
    "search": set(),
    # targets, not trials (--n-targets); its conditions are blur levels; threads, no traces
    "interface": {"--trials", "--conditions", "--executor", "--save-traces"},
    "calibrate": {"--trials", "--conditions", "--executor", "--save-traces"},
    # the library's run_sweep/run_count_study take neither yet (the one study engine will)
    "sweep": {"--concurrency", "--save-traces"},
    "count": {"--concurrency", "--save-traces"},
    # conditions are --robots x --sharing x --planning; run_team_study runs serially
    "team": {"--conditions", "--executor", "--workers", "--concurrency", "--save-traces"},
    # run_query_study builds the embedded VLM itself
    "query": {"--backend", "--model", "--base-url", "--capabilities", "--concurrency",
              "--save-traces"},
    # held-out seeds are fixed by the library (disjoint from calibration's)
    "stop": {"--seed", "--executor", "--concurrency", "--save-traces"},
    "baselines": {"--conditions", "--concurrency", "--save-traces"},  # its groups are fixed
    # the fit's conditions are Random and Coverage; run_fit builds the embedded VLM itself
    "fit": {"--conditions", "--backend", "--model", "--base-url", "--capabilities",
            "--executor", "--concurrency", "--save-traces"},
    # --episodes on seeds 1 000 000 + i, for one --planner
    "calibrate-stop": {"--trials", "--seed", "--conditions", "--concurrency", "--save-traces"},
}  # fmt: skip


def _study(name: str):  # type: ignore[no-untyped-def]
    return typer.main.get_command(app).get_command(None, "study").get_command(None, name)


def test_every_study_has_the_common_options_it_can_take() -> None:
    study = COMMANDS["study"]
    assert isinstance(study, Group) and set(study.commands) == set(LACKS)
    for name, lacks in LACKS.items():
        shown = {o for p in _study(name).params for o in p.opts if not getattr(p, "hidden", 0)}
        assert {o for o in COMMON if o not in shown} == lacks, name


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "plan_ms_median"} for r in csv.DictReader(fh)]


def test_team_trials_and_seed_are_the_old_seeds(tmp_path: Path) -> None:
    base = ["--preset", "quick", "--robots", "1,2", "--sharing", "full", "--planning"]
    base += ["coordinated"]
    assert main(["team-study", *base, "--seeds", "2", "--out", str(tmp_path / "old")]) == 0
    new = ["study", "team", *base, "--trials", "2", "--seed", "0", "-o", str(tmp_path / "new")]
    assert main(new) == 0
    assert _rows(tmp_path / "old" / "trials.csv") == _rows(tmp_path / "new" / "trials.csv")
    assert (
        main(["study", "team", *base, "--trials", "1", "--seed", "5", "-o", str(tmp_path / "s")])
        == 0
    )
    assert json.loads((tmp_path / "s" / "config.json").read_text())["seeds"] == [5]


def test_team_seeds_with_another_seed_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["team-study", "--seeds", "2", "--seed", "3", "--out", str(tmp_path / "t")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trials N --seed 0" in err[0]
    assert not (tmp_path / "t").exists()


COUNT = ["--preset", "quick", "--truths", "6", "--modes", "known", "--trials", "1"]
COUNT += ["--calibration-targets", "50", "--executor", "serial", "--no-progress"]


def test_count_condition_is_the_old_conditions(tmp_path: Path) -> None:
    cfgs = []
    for i, flag in enumerate(("--condition", "--conditions")):
        out = tmp_path / f"c{i}"
        assert main(["study", "count", *COUNT, flag, "random", "--out", str(out)]) == 0
        cfg = json.loads((out / "config.json").read_text())
        cfgs.append(cfg["conditions"])
    assert cfgs[0] == cfgs[1] and "random" in json.dumps(cfgs[0])


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--conditions", "random", "--condition", "coverage"], "give the planner once"),
        (["--conditions", "random,coverage"], "one planner spec"),
        (["--backend", "nope"], "unknown backend"),
        (["--backend", "embedded", "--capabilities", "no-n"], "capabilities"),
    ],
)
def test_count_option_mistakes_are_one_line(
    extra: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["study", "count", *COUNT, *extra, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "c").exists()


def test_sweep_takes_the_backend_and_keeps_the_default(tmp_path: Path) -> None:
    argv = ["study", "sweep", "--preset", "quick", "--grid", "sensor.radius=0", "--trials", "1"]
    argv += ["--conditions", "random", "--no-calibrate", "--executor", "serial", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "d")]) == 0
    assert main([*argv, "--backend", "embedded-ideal", "--out", str(tmp_path / "i")]) == 0
    default = json.loads((tmp_path / "d" / "config.json").read_text())["backend"]
    ideal = json.loads((tmp_path / "i" / "config.json").read_text())["backend"]
    assert default == {"base_url": None, "cache_path": None, "capabilities": None,
                       "kind": "embedded", "model": None, "replay": False, "vlm": None}  # fmt: skip
    assert ideal == {**default, "kind": "embedded-ideal"}


@pytest.mark.parametrize("study", ["sweep", "count", "team", "stop", "baselines", "calibrate-stop"])
def test_a_remote_backend_asks_first(
    study: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # nobody to ask
    out = tmp_path / ("stop.json" if study == "calibrate-stop" else "out")
    argv = ["study", study, "--preset", "quick", "--backend", "openai"]
    argv += ["--base-url", "http://127.0.0.1:9/v1", "--out", str(out)]
    argv += ["--grid", "sensor.radius=0"] if study == "sweep" else []
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "pass --yes" in err[-1] and "127.0.0.1:9" in err[0]
    assert not out.exists()
