"""`vlmsearch study interface` (paper §V-A, Fig. 2) and `study calibrate` (reliability weights)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vlmsearch.cli import confirm, fail
from vlmsearch.cli.checks import check_cache, check_out_dir, check_out_file, number, seed_option
from vlmsearch.cli.common import StudyOptions, study_command
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import same_as
from vlmsearch.config import Preset
from vlmsearch.errors import ConfigError

commands = command_app()


if TYPE_CHECKING:  # pragma: no cover - typing only
    from vlmsearch.study.targets import BlurSpec

_CACHE_HELP = (
    "SQLite response cache: answers are stored and a rerun replays them for free "
    "(default with --backend openai: a cache file beside the output)."
)


_PRESET_HELP = (
    "Preset the targets and the VLM come from (paper, quick): world.vocabulary, "
    "world.image_size, world.appearance_jitter, the blur range and the vlm section."
)
_VOCABULARY_HELP = "Attribute vocabulary (default: the preset's). " + same_as("--vocabulary")
_IMAGE_SIZE_HELP = "Image side in pixels (default: the preset's). " + same_as("--image-size")


#: What the elicitation studies share with the trial studies: they run on the study engine
#: (one trial = one interface asked about one target), so they take its executor, workers,
#: concurrency and traces (the raw answers of each item).
_ELICIT: dict[str, Any] = {
    "helps": {
        "preset": _PRESET_HELP,
        "workers": "Worker processes (default: 1, this process; the embedded VLM is fast).",
        "concurrency": "Requests in flight, in threads (default: 1 embedded, 8 openai).",
        "save_traces": "Write each item's raw VLM answers and parsed distributions "
        "(traces/CONDITION/INTERFACE_targetNNNN.json).",
    },
}


def _blur(text: str, preset: Preset) -> BlurSpec:
    """--blur: 'uniform' is the preset's blur range (U[0, 1] in the paper), or sharp, or a level."""
    from vlmsearch.study.interface_answers import preset_blur

    t = text.strip().lower()
    if t == "uniform":
        return preset_blur(preset.blur)
    if t == "sharp":
        return "sharp"
    try:
        level = float(t)
    except ValueError:
        fail(f"--blur must be 'uniform', 'sharp' or a level in [0, 1], got {text!r}")
    if not (math.isfinite(level) and 0.0 <= level <= 1.0):
        fail(f"--blur level must be in [0, 1], got {text!r}")
    return level


def _check_world(preset: Preset) -> None:
    """Refuse the embedded VLM on a vocabulary with `kind` in the grid world (one line): it
    reads kind from first-person crops only, and the 2D renderer does not draw kind."""
    from vlmsearch.world.attributes import get_vocabulary

    names = get_vocabulary(preset.world.vocabulary).attribute_names
    if (
        preset.world.engine == "grid"
        and "kind" in names
        and preset.backend.kind in ("embedded", "embedded-ideal")
    ):
        fail(
            "the embedded VLM reads kind from first-person crops only and the grid world "
            "does not draw it: add --set world.engine=miniworld, or ask a real VLM "
            "(--backend openai)"
        )


def _backend(opts: StudyOptions, preset: Preset) -> tuple[Any, Any, Any]:
    """The study's `BackendSpec`, its backend built here (for the cost estimate) and the
    client limits of `opts` (--concurrency, --rpm, --tpm)."""
    from vlmsearch.cli.search import backend_spec
    from vlmsearch.study.backends import build_backend

    limits = opts.limits(preset)
    spec = backend_spec(preset, None, False)
    return spec, build_backend(spec, limits), limits


def _engine(opts: StudyOptions, limits: Any, backend: Any) -> dict[str, Any]:
    """The engine's run options; a remote VLM keeps 8 requests in flight unless told."""
    from vlmsearch.vlm.base import is_local

    run = opts.engine(limits)
    default = run["concurrency"] == 1 and opts.executor == "local" and opts.workers is None
    if default and not is_local(backend):  # remote servers wait on I/O
        run["concurrency"] = 8
    return run


def _confirm(backend: Any, plan: Any, yes: bool) -> None:
    """Print what a study will send; ask before spending money on a remote backend."""
    from vlmsearch.vlm.base import is_local

    typer.echo(f"{backend!r}: {plan.describe()}", err=True)
    if not is_local(backend):
        confirm("Send these requests?", yes)


@study_command(commands, "interface", **_ELICIT)
def interface_study(
    *,
    out: Path = typer.Option(Path("results/interface-study"), "--out", "-o", help="Output folder."),
    n_targets: int = typer.Option(500, min=1, help="Targets per condition (the paper: 500)."),
    interfaces: str = typer.Option(
        "all",
        help="'all' or a comma list of: direct-score, direct-probability, token-logprob, "
        "sampling, verbal-top1, verbal-topk.",
    ),
    blur: str = typer.Option(
        "uniform",
        help="Blur of the views: 'uniform' (level ~ U[0, 1], the paper's search setting), "
        "'sharp', or a fixed level in [0, 1].",
    ),
    sharp_twin: bool = typer.Option(
        True,
        "--sharp-twin/--no-sharp-twin",
        help="Also run the 'sharp' condition: the same targets unblurred (paired design).",
    ),
    seed: int = seed_option(0, "Seed of targets, queries and bootstrap."),
    vocabulary: str | None = typer.Option(None, help=_VOCABULARY_HELP),
    image_size: int | None = typer.Option(None, min=16, max=512, help=_IMAGE_SIZE_HELP),
    cache: Path | None = typer.Option(None, help=_CACHE_HELP),
    n_boot: int = typer.Option(1000, min=10, help="Bootstrap resamples per CI."),
    opts: StudyOptions,
) -> None:
    """Compare the six uncertainty-elicitation interfaces (paper Fig. 2).

    Writes OUT/metrics.csv (accuracy, NLL, Brier, ECE, FCR@0.9 with coverage, 95 % CIs,
    failures per condition x interface x attribute, pooled rows attribute=all),
    OUT/answers.parquet (every answer), OUT/config.json (with the effective preset) and
    OUT/interfaces.png. Targets and the embedded VLM come from the preset and --set.
    """
    from rich.console import Console

    from vlmsearch.study.interface_answers import make_study_targets, parse_interfaces
    from vlmsearch.study.interface_plan import plan_study
    from vlmsearch.study.interface_study import run_interface_study
    from vlmsearch.study.store import check_study_kind

    p = opts.effective(world=False, vocabulary=vocabulary, image_size=image_size)
    _check_world(p)
    names = parse_interfaces(interfaces)
    blur_spec = _blur(blur, p)
    check_out_dir(out)
    if cache is None and p.backend.kind == "openai":
        cache = out / "responses.sqlite"
    check_cache(cache)
    spec, be, limits = _backend(opts, p)
    check_study_kind(out, "interface")
    targets = make_study_targets(
        n_targets,
        p.world.vocabulary,
        seed=seed,
        blur=blur_spec,
        image_size=p.world.image_size,
        appearance_jitter=p.world.appearance_jitter,
        sharp_twin=sharp_twin,
        world_engine=p.world.engine,
    )
    _confirm(be, plan_study(be, names, targets), opts.yes)
    result = run_interface_study(
        spec,
        names,
        targets,
        seed=seed,
        n_boot=n_boot,
        progress=opts.progress,
        cache=cache,
        out=out,
        engine=_engine(opts, limits, be),
        extra_config={
            "cache": None if cache is None else str(cache),
            "base_url": p.backend.base_url,
        },
        preset=p,
    )
    console = Console(width=max(100, Console().width))
    for cond in result.config["conditions"]:
        console.print(result.table(cond))
    cfg = result.config
    typer.echo(
        f"{cfg['n_queries']} queries, {cfg['n_failed_answers']} failed answers, "
        f"{cfg['elapsed_s']:.1f} s; wrote {out}/metrics.csv, answers, config.json, interfaces.png"
    )


@study_command(commands, "calibrate", **_ELICIT)
def calibrate(
    *,
    out: Path = typer.Option(
        Path("calibration.json"), "--out", "-o", help="Calibration JSON file to write."
    ),
    interface: str = typer.Option(
        "direct-score", "--interface", "-i", help="Elicitation interface to calibrate."
    ),
    n_targets: int = typer.Option(500, min=1, help="Calibration-split targets."),
    seed: int = seed_option(0, "Seed of the calibration targets and the fit."),
    vocabulary: str | None = typer.Option(None, help=_VOCABULARY_HELP),
    blur: str = typer.Option(
        "uniform",
        help="Blur of the calibration views: 'uniform' (the preset's range, U[0, 1]), "
        "'sharp' or a level.",
    ),
    n_bins: int = typer.Option(4, min=1, max=20, help="Quality bins (quantiles of image quality)."),
    n_samples: int = typer.Option(
        32, min=1, help="Representative answers kept per (bin, true value) for the planner."
    ),
    holdout: float = typer.Option(
        0.25,
        callback=number(0.0, 0.9),
        help="Share of targets held out to report NLL before/after, in [0, 0.9].",
    ),
    image_size: int | None = typer.Option(None, min=16, max=512, help=_IMAGE_SIZE_HELP),
    cache: Path | None = typer.Option(None, help=_CACHE_HELP),
    opts: StudyOptions,
) -> None:
    """Fit reliability weights w(attribute, image quality) and the observation model.

    Uses the calibration split (never the evaluation images). Per attribute and quality bin
    (image_quality quantiles), w in [0, 1] minimizes the NLL of q^w / sum q^w. Prints the
    weights and the held-out NLL before/after tempering; use the file with `search`/`episode`.
    Targets and the embedded VLM come from the preset and --set; the file records the
    effective preset. The answers are kept in the study folder beside OUT (OUT's stem +
    .study/: trial log, lock): a killed run resumes, a refit reuses them.
    """
    from vlmsearch.study.calibration_study import min_calibration_targets, run_calibration
    from vlmsearch.study.interface_answers import parse_interfaces
    from vlmsearch.study.interface_plan import plan_study
    from vlmsearch.study.store import check_study_kind
    from vlmsearch.study.targets import make_target_set

    p = opts.effective(world=False, vocabulary=vocabulary, image_size=image_size)
    _check_world(p)
    names = parse_interfaces(interface)
    if len(names) != 1:
        fail(f"--interface takes exactly one interface name, got {interface!r}")
    name = names[0]
    need = min_calibration_targets(n_bins)
    if n_targets < need:
        fail(
            f"--n-targets {n_targets} is too few to calibrate with --n-bins {n_bins}: give at "
            f"least {need}, so that every quality bin has answers to fit and to hold out"
        )
    blur_spec = _blur(blur, p)
    check_out_file(out, "--out")
    folder = out.with_name(out.stem + ".study")
    check_out_dir(folder)
    if cache is None and p.backend.kind == "openai":
        cache = out.with_name(out.stem + ".responses.sqlite")
    check_cache(cache)
    spec, be, limits = _backend(opts, p)
    check_study_kind(folder, "calibrate")
    preview = make_target_set(
        n_targets,
        p.world.vocabulary,
        split="calibration",
        seed=seed,
        blur=blur_spec,
        image_size=p.world.image_size,
        appearance_jitter=p.world.appearance_jitter,
        world_engine=p.world.engine,
    )
    _confirm(be, plan_study(be, [name], {"calibration": preview}), opts.yes)
    try:
        cal = run_calibration(
            spec,
            name,
            n_targets=n_targets,
            vocabulary=p.world.vocabulary,
            seed=seed,
            blur=blur_spec,
            image_size=p.world.image_size,
            appearance_jitter=p.world.appearance_jitter,
            world_engine=p.world.engine,
            preset=p,
            n_bins=n_bins,
            n_samples=n_samples,
            holdout=holdout,
            cache=cache,
            progress=opts.progress,
            out=folder,
            engine=_engine(opts, limits, be),
        )
    except ConfigError as exc:
        fail(str(exc))
    cal.save(out)
    _print_calibration(cal)
    typer.echo(f"wrote {out}")


def _print_calibration(cal: Any) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=max(100, Console().width))
    t = Table(
        title=f"Reliability weights w ({cal.interface}, {cal.metadata.get('model')})",
        caption="quality: image_quality of the view (higher is sharper); "
        "NLL: held-out, nats, untempered (w=1) and tempered (w)",
        header_style="bold",
    )
    for col in (
        "attribute",
        "bin",
        "quality range",
        "w",
        "accuracy",
        "n fit",
        "n held",
        "NLL w=1",
        "NLL w",
    ):
        t.add_column(
            col,
            justify="left" if col in ("attribute", "quality range") else "right",
            no_wrap=True,
        )
    for attr, reps in cal.reports.items():
        for r in reps:
            lo = "-inf" if not math.isfinite(r.lo) else f"{r.lo:.3f}"
            hi = "+inf" if not math.isfinite(r.hi) else f"{r.hi:.3f}"
            t.add_row(
                attr,
                str(r.bin),
                f"[{lo}, {hi})",
                f"{r.weight:.3f}",
                _f(r.accuracy),
                str(r.n_fit),
                str(r.n_holdout),
                _f(r.nll_holdout_before),
                _f(r.nll_holdout_after),
                end_section=r.bin == len(reps) - 1,
            )
    console.print(t)
    for attr, d in cal.holdout_nll.items():
        console.print(
            f"held-out NLL {attr:>8}: {_f(d['before'])} before -> {_f(d['after'])} after "
            f"tempering (n = {int(d['n'])})"
        )
    fails = cal.metadata.get("failures") or {}
    if any(fails.values()):
        console.print(f"failed answers left out of the fit: {fails}")


def _f(x: float) -> str:
    with contextlib.suppress(TypeError, ValueError):
        if math.isfinite(float(x)):
            return f"{float(x):.4f}"
    return "—"
