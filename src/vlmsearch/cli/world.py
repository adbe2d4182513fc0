"""World commands: `vlmsearch world scenario|render|demo`.

`scenario --seed S` and `demo --seed S` show the world `episode --seed S` runs in: all three
take it from `World(preset, S)`, so one seed means one environment everywhere. On a map
(``demo --set world.map=builtin:office``) the demo also draws the world: ``map.png``, the
walls dark, the candidates in their colours (the target framed gold), the robot at its
start and the cells its sensor sees from there.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from vlmsearch.cli import fail
from vlmsearch.cli.checks import check_out_dir, check_out_file, number, seed_option
from vlmsearch.cli.describe import LENIENT_HELP, VOCABULARY_HELP, read_description
from vlmsearch.cli.lazy import command_app
from vlmsearch.cli.options import SET_OPTION, effective_preset, same_as
from vlmsearch.config import Preset, get_preset
from vlmsearch.util import atomic_write, atomic_write_text
from vlmsearch.world import degrade, get_vocabulary, parse_description, render
from vlmsearch.world.attributes import Description
from vlmsearch.world.scenario import Scenario
from vlmsearch.world.vocabulary import AttributeFamily

commands = command_app()


_SEED_HELP = "Environment seed (the same world as `episode --seed`)."


def _scenario(preset: Preset, seed: int) -> Scenario:
    from vlmsearch.world.simulator import World

    return World(preset, seed).scenario


@commands.command("scenario")
def scenario(
    preset: str = typer.Option("paper", help="Preset name (paper, quick)."),
    seed: int = seed_option(0, _SEED_HELP),
    description: str | None = typer.Option(
        None,
        help='Target description, free-form: "red striped triangle", "a reddish star that is '
        'not dotted"; default: sampled. ' + same_as("--description"),
    ),
    vocabulary: str | None = typer.Option(
        None, help=f"{VOCABULARY_HELP} Default: preset's. {same_as('--vocabulary')}"
    ),
    lenient: bool = typer.Option(False, help=LENIENT_HELP),
    hard_fraction: float | None = typer.Option(
        None,
        callback=number(0.0, 1.0),
        help="Fraction of hard distractors in [0, 1] (default: preset's). "
        + same_as("--hard-fraction"),
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the scenario as JSON."),
) -> None:
    """Generate one seeded environment and print it."""
    if vocabulary is not None:
        get_vocabulary(vocabulary)
    if description is not None:
        vocab = vocabulary or get_preset(preset).world.vocabulary
        description = read_description(description, vocab, lenient)
    # aliases of --set world.vocabulary / world.description / world.hard_fraction
    p = effective_preset(
        preset, vocabulary=vocabulary, description=description, hard_fraction=hard_fraction
    )
    scen = _scenario(p, seed)
    if as_json:
        typer.echo(scen.to_json())
        return
    typer.echo(
        f"{scen.width}x{scen.height} grid, {len(scen.candidates)} candidates, "
        f"target: {scen.description.text()} (id {scen.target_id})"
    )
    for c in scen.candidates:
        mark = "*" if c.id == scen.target_id else " "
        attrs = " ".join(v for _, v in c.attributes)
        typer.echo(f" {mark} id {c.id:2d} at ({c.x:2d},{c.y:2d}): {attrs}")


@commands.command("render")
def render_cmd(
    description: str = typer.Argument(..., help='Object to draw, e.g. "red striped triangle".'),
    out: Path | None = typer.Option(None, "--out", "-o", help="PNG file to write (required)."),
    output: Path | None = typer.Option(None, "--output", hidden=True),  # the old spelling
    blur: float = typer.Option(0.0, callback=number(0.0, 1.0), help="Blur level in [0, 1]."),
    seed: int = seed_option(0, "Seed of the view jitter and noise."),
    size: int = typer.Option(64, min=16, max=512, help="Image side in pixels."),
    vocabulary: str = typer.Option("default", help=VOCABULARY_HELP),
    lenient: bool = typer.Option(False, help=LENIENT_HELP),
) -> None:
    """Render a described object (missing attributes drawn at random) and write a PNG."""
    from PIL import Image

    if out is not None and output is not None and out != output:
        fail("give the PNG file once, with --out")
    path = out or output
    if path is None:
        fail("missing option --out FILE.png")
    vocab = get_vocabulary(vocabulary)
    desc = parse_description(read_description(description, vocabulary, lenient), vocab)
    if path.suffix.lower() != ".png":
        fail(f"output must be a .png file, got {path.name!r}")
    check_out_file(path, "--out", (".png",))
    rng = np.random.default_rng(seed)
    attrs = {f.name: _pick(desc, f, rng) for f in vocab}
    img = (
        degrade(render(attrs, rng, size=size), blur, rng)
        if blur > 0
        else render(attrs, rng, size=size)
    )
    atomic_write(path, lambda p: Image.fromarray(img).save(p, format="PNG"))
    typer.echo(f"wrote {path} ({' '.join(attrs.values())}, blur {blur:g})")


def _pick(desc: Description, fam: AttributeFamily, rng: np.random.Generator) -> str:
    """The value to draw: the described one, else one drawn ∝ D_a (uniform when free)."""
    free = fam.values[int(rng.integers(fam.k))]  # drawn always: renders keep their pixels
    if fam.name not in desc.described:
        return free
    w = np.array([desc.weight(fam.name, v) for v in fam.values])
    if np.count_nonzero(w) == 1:
        return fam.values[int(np.argmax(w))]
    return fam.values[int(rng.choice(fam.k, p=w / w.sum()))]


@commands.command("demo")
def demo(
    preset: str = typer.Option("paper", help="Preset name."),
    seed: int = seed_option(0, _SEED_HELP),
    out: Path = typer.Option(Path("results/demo"), "--out", "-o", help="Output folder."),
    sets: list[str] | None = SET_OPTION,
) -> None:
    """World demo: generate a scenario, render every candidate, write a contact sheet (and,
    on a map, map.png: the walls, the candidates and the robot's start)."""
    from PIL import Image

    from vlmsearch.env.render import render_map
    from vlmsearch.world.simulator import World

    p = effective_preset(preset, sets) if sets else get_preset(preset)
    check_out_dir(out)
    world = World(p, seed)
    scen = world.scenario
    rng = np.random.default_rng(seed)
    tiles = [
        render(c.attribute_dict(), rng, size=p.world.image_size, style=c.style)
        for c in scen.candidates
    ]
    sheet = np.concatenate(tiles, axis=1)
    atomic_write(out / "candidates.png", lambda f: Image.fromarray(sheet).save(f, format="PNG"))
    atomic_write_text(out / "scenario.json", json.dumps(scen.to_dict(), indent=2))
    where = ""
    if p.world.map is not None:
        plan, start = world.floor_plan, world.layout.start
        img = render_map(world, start, [start], p.sensor.radius)
        atomic_write(out / "map.png", lambda f: Image.fromarray(img).save(f, format="PNG"))
        where = f"map {plan.name} ({plan.shape[0]}x{plan.shape[1]}, {plan.n_free} free cells), "
    typer.echo(f"{where}target: {scen.description.text()} (id {scen.target_id}); wrote {out}/")
