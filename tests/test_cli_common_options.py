"""The study commands share their options (issue 26): one spelling each, old ones hidden."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
import typer

from vlmsearch.cli import COMMANDS, Group, app, main
from vlmsearch.cli.common import StudyOptions, study_command  # at the top: typer reads hints

COMMON = ("--preset", "--set", "--trials", "--seed", "--conditions", "--out", "--backend",
          "--model", "--base-url", "--capabilities", "--executor", "--workers",
          "--concurrency", "--save-traces")  # fmt: skip

#: What each study lacks of `COMMON`, and why; a study that gains one updates this table.
LACKS = {
    "search": set(),
    # one trial is one interface asked about one target: --n-targets, not --trials (the
    # preset's trials count episodes and go to config.json and the calibration file as
    # they are); its conditions are blur levels (--blur, --sharp-twin), its arms --interfaces
    "interface": {"--trials", "--conditions"},
    # the same, for the one interface it fits (--interface)
    "calibrate": {"--trials", "--conditions"},
    "sweep": set(),
    "count": set(),
    "team": set(),  # --conditions: the planners run in every --robots x --sharing x --planning
    "query": set(),
    # held-out seeds are fixed by the library (disjoint from calibration's, seeds 0 + i)
    "stop": {"--seed"},
    "baselines": {"--conditions"},  # each group (field, pouct, pouct-1s) fixes its planners
    "fit": {"--conditions"},  # its objective is Random's and Coverage's: the planners are fixed
    # --episodes on the fixed seeds 1 000 000 + i (no --trials, --seed), for one --planner
    # (the threshold certifies one planner: no --conditions)
    "calibrate-stop": {"--trials", "--seed", "--conditions"},
}  # fmt: skip


def _study(name: str):  # type: ignore[no-untyped-def]
    return typer.main.get_command(app).get_command(None, "study").get_command(None, name)


def test_every_study_has_the_common_options_it_can_take() -> None:
    study = COMMANDS["study"]
    assert isinstance(study, Group) and set(study.commands) == set(LACKS)
    for name, lacks in LACKS.items():
        shown = {o for p in _study(name).params for o in p.opts if not getattr(p, "hidden", 0)}
        assert {o for o in COMMON if o not in shown} == lacks, name


#: Every flag of `cli.common.COMMON`; of them, the ones whose default and help are the
#: study's own (its size, seeds, axes and output) are declared by each study (`OWN`).
COMMON_FLAGS = {"--preset", "--set", "--backend", "--model", "--base-url", "--capabilities",
                "--executor", "--workers", "--address", "--concurrency", "--save-traces",
                "--progress", "--rpm", "--tpm", "--yes", "-y"}  # fmt: skip
OWN = {"--trials", "--seed", "--conditions", "--out"}


def test_the_shared_options_have_one_definition() -> None:
    """No study declares a shared option itself: they all come from `COMMON`."""
    from vlmsearch.cli.common import COMMON

    for name in LACKS:
        for p in _study(name).params:
            if p.name not in COMMON:
                assert not set(p.opts) & COMMON_FLAGS, (name, p.opts)


def test_study_command_adds_the_shared_options_and_refuses_unknown_ones() -> None:
    from typer.testing import CliRunner

    from vlmsearch.cli.lazy import command_app
    from vlmsearch.config import get_preset

    with pytest.raises(KeyError, match="nope"):
        study_command(command_app(), "x", without={"nope"})

    def no_opts(*, out: Path = Path("x")) -> None: ...

    with pytest.raises(TypeError, match="opts"):
        study_command(command_app(), "x")(no_opts)

    seen: list[StudyOptions] = []

    def tiny(*, n: int = typer.Option(1), opts: StudyOptions) -> None:
        seen.append(opts)

    app = command_app()
    study_command(app, "tiny", without={"address"}, defaults={"preset": "quick"})(tiny)
    assert CliRunner().invoke(app, ["--n", "2", "--workers", "1", "--yes"]).exit_code == 0
    opts = seen[0]
    assert (opts.preset, opts.workers, opts.yes, opts.executor) == ("quick", 1, True, "local")
    assert "address" not in opts.declared
    engine = opts.engine(opts.limits(get_preset("quick")))
    assert engine == {"executor": "local", "workers": 1, "concurrency": 1,
                      "save_traces": False, "progress": True}  # fmt: skip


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


@pytest.mark.parametrize(
    "study", ["sweep", "count", "team", "stop", "baselines", "calibrate-stop", "query", "fit"]
)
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


#: A tiny run of each study that takes trials, and the library function it calls.
TINY = {
    "sweep": ("vlmsearch.study.sweep.run_sweep",
              ["--grid", "sensor.radius=0", "--conditions", "random", "--no-calibrate"]),
    "count": ("vlmsearch.study.count_study.run_count_study",
              ["--truths", "6", "--modes", "known", "--trials", "1", "--conditions", "random"]),
    "team": ("vlmsearch.study.team_study.run_team_study",
             ["--robots", "1", "--sharing", "full", "--planning", "coordinated", "--trials", "1"]),
    "query": ("vlmsearch.study.query_study.run_query_study",
              ["--trials", "1", "--policies", "every", "--conditions", "random"]),
    "stop": ("vlmsearch.study.stop_study.run_stop_study",
             ["--trials", "1", "--episodes", "1", "--conditions", "random"]),
    "baselines": ("vlmsearch.study.baselines.run_baseline_study", ["--trials", "1"]),
    "fit": ("vlmsearch.study.fit.run_fit", ["--trials", "1"]),
}  # fmt: skip


@pytest.mark.parametrize("study", sorted(TINY))
def test_the_common_options_reach_the_library(
    study: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target, extra = TINY[study]
    seen: dict[str, object] = {}

    def spy(*args: object, **kwargs: object) -> None:
        seen.update(kwargs, args=args)
        raise typer.Exit(0)

    monkeypatch.setattr(target, spy)
    argv = ["study", study, "--preset", "quick", *extra, "--out", str(tmp_path / "o")]
    # threads need a process executor (serial refuses --concurrency > 1)
    assert main([*argv, "--concurrency", "2", "--save-traces", "--workers", "1"]) == 0, study
    assert seen["concurrency"] == 2 and seen["save_traces"] is True and seen["workers"] == 1
    seen.clear()
    assert main([*argv, "--executor", "serial"]) == 0
    assert seen["executor"] == "serial" and seen["save_traces"] is False


@pytest.mark.parametrize("study", sorted(TINY))
def test_trials_is_an_alias_of_set_trials(
    study: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--trials N` and `--set trials=N` run the same study (one preset, one count); with
    neither, the study's own default count (query, stop, baselines, fit: 40; team: 20)."""
    target = TINY[study][0]
    runs: list[dict[str, object]] = []

    def spy(*args: object, **kwargs: object) -> None:  # callbacks (on_stage) differ per run
        runs.append({k: v for k, v in {**kwargs, "args": args}.items() if not callable(v)})
        raise typer.Exit(0)

    monkeypatch.setattr(target, spy)
    argv = ["study", study, "--preset", "quick", *_without_trials(TINY[study][1])]
    for given in (["--trials", "3"], ["--set", "trials=3"], []):
        assert main([*argv, *given, "--out", str(tmp_path / "o")]) == 0
    flag, key, default = runs
    assert flag == key and flag != default
    want = {"team": 20, "sweep": 6, "count": 6}.get(study, 40)  # quick's own count is 6
    assert _count(study, default) == want and _count(study, flag) == 3


def _without_trials(args: list[str]) -> list[str]:
    out, skip = [], False
    for a in args:
        if skip or a == "--trials":
            skip = not skip
            continue
        out.append(a)
    return out


def _count(study: str, run: dict[str, object]) -> object:
    """The trial count a study's library function was given."""
    if study == "team":
        return len(run["seeds"])  # type: ignore[arg-type]
    if study == "baselines":  # the field group's trials (POUCT's have their own flags)
        return run["args"][2][0].trials  # type: ignore[index]
    return run["trials"]


@pytest.mark.parametrize("study", ["query", "fit"])
def test_query_and_fit_take_the_backend(
    study: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target, extra = TINY[study]
    seen: dict[str, object] = {}

    def spy(*args: object, **kwargs: object) -> None:
        seen.update(kwargs, args=args)
        raise typer.Exit(0)

    monkeypatch.setattr(target, spy)
    argv = ["study", study, "--preset", "quick", *extra, "--backend", "embedded-ideal"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 0
    preset = seen["base"] if study == "fit" else seen["args"][0]  # type: ignore[index]
    assert preset.backend.kind == "embedded-ideal"  # type: ignore[attr-defined]


def test_team_conditions_are_its_planners(tmp_path: Path) -> None:
    argv = ["study", "team", "--preset", "quick", "--robots", "2", "--sharing", "full",
            "--planning", "coordinated", "--trials", "1", "--executor", "serial"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "d")]) == 0
    assert main([*argv, "--conditions", "eig", "--out", str(tmp_path / "e")]) == 0
    default, given = ((tmp_path / d / "trials.csv").read_bytes() for d in ("d", "e"))
    assert default == given
    two = ["--conditions", "eig,eig:alpha=1:beta=0", "--out", str(tmp_path / "two")]
    assert main([*argv, *two]) == 0
    rows = list(csv.DictReader((tmp_path / "two" / "trials.csv").open()))
    assert [r["condition"] for r in rows] == ["eig-0.5-0.5", "eig-1-0"]


def test_stop_study_runs_on_the_executor_it_is_given(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`study stop --executor serial` reaches both stages: calibration episodes and trials."""
    import vlmsearch.study.executors as executors

    asked: list[str] = []
    real = executors.make_executor

    def spy(name: str, **kw: object):  # type: ignore[no-untyped-def]
        asked.append(name)
        return real(name, **kw)  # type: ignore[arg-type]

    for mod in ("vlmsearch.study.engine", "vlmsearch.study.stop_calibration",
                "vlmsearch.study.executors"):  # fmt: skip
        monkeypatch.setattr(f"{mod}.make_executor", spy)
    argv = ["study", "stop", "--preset", "quick", "--conditions", "random", "--trials", "1",
            "--episodes", "1", "--eps", "0.5", "--executor", "serial", "--no-progress"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "s")]) == 0
    assert asked and set(asked) == {"serial"}


def test_calibrate_stop_takes_concurrency_and_traces(tmp_path: Path) -> None:
    argv = ["study", "calibrate-stop", "--preset", "quick-wide-view", "--set", "search.t_max=80",
            "--planner", "coverage", "--episodes", "24", "--eps", "0.2", "--delta", "0.2",
            "--executor", "serial"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "one.json")]) == 0
    two = ["--concurrency", "2", "--workers", "1", "--executor", "local", "--save-traces"]
    assert main([*argv, *two, "--out", str(tmp_path / "two.json")]) == 0
    one, other = (json.loads((tmp_path / f).read_text()) for f in ("one.json", "two.json"))

    def untimed(cal: dict) -> dict:  # type: ignore[type-arg]
        return {k: v for k, v in cal["evidence"].items() if k != "wall_s"}

    assert one["lam"] == other["lam"] and untimed(one) == untimed(other)
    assert len(list((tmp_path / "two.study" / "traces").glob("*.jsonl"))) == 24
    assert not (tmp_path / "one.study" / "traces").exists()


def _trial_rows(path: Path) -> list[dict[str, str]]:
    """The rows without their timings (planning milliseconds, wall seconds)."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if "_ms" not in k and k != "wall_s"} for r in rows]


@pytest.mark.parametrize(
    ("study", "table"), [("team", "trials.csv"), ("query", "query_trials.csv")]
)
def test_concurrency_and_traces_on_a_tiny_run(study: str, table: str, tmp_path: Path) -> None:
    argv = ["study", study, "--preset", "quick", *TINY[study][1]]
    argv += [] if study == "team" else ["--no-progress"]
    assert main([*argv, "--executor", "serial", "--out", str(tmp_path / "one")]) == 0
    two = ["--concurrency", "2", "--workers", "1", "--save-traces", "--out", str(tmp_path / "two")]
    assert main([*argv, *two]) == 0
    assert _trial_rows(tmp_path / "one" / table) == _trial_rows(tmp_path / "two" / table)
    assert not list((tmp_path / "one").rglob("traces/*"))
    assert list((tmp_path / "two").rglob("traces/*"))


@pytest.mark.parametrize(
    ("study", "bad"),
    [(s, ["--concurrency", "0"]) for s in ("team", "fit", "query", "stop", "baselines")]
    + [(s, ["--executor", "nope"]) for s in ("team", "fit", "query", "stop", "baselines")],
)
def test_bad_common_options_are_one_line(
    study: str, bad: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["study", study, "--preset", "quick", *TINY[study][1], *bad]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error:"), err
    assert not (tmp_path / "o").exists()
