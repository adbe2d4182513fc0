"""User mistakes and hostile files through the real entry point: one stderr line, exit 2.

Every case runs `vlmsearch.cli.main`, checks the exit code, that stderr is exactly one
``vlmsearch: error:`` line (no traceback) and that every file already in the folder is
byte-for-byte and mode-for-mode untouched, with nothing added.
"""

from __future__ import annotations

import json
import os
import sqlite3
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.cli import main
from vlmsearch.world.attributes import get_vocabulary

SEARCH = ["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random"]
SEARCH += ["--executor", "serial", "--no-progress"]


def snapshot(root: Path) -> dict[str, tuple[bytes | None, int]]:
    """Every path under `root` with its bytes (None for a folder) and mode."""
    return {
        str(p.relative_to(root)): (
            None if p.is_dir() else p.read_bytes() if p.is_file() else b"",  # a FIFO: not read
            p.lstat().st_mode,
        )
        for p in sorted(root.rglob("*"))
    }


def one_error(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("vlmsearch: error: "), lines
    return lines[0]


def png_header(width: int, height: int) -> bytes:
    """A PNG that declares `width` x `height` (no pixel data: readers stop at the header)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b"")


def _blocker(tmp: Path) -> Path:
    """A regular file where a folder should be: nothing can be written below it (even by
    root, unlike a chmod'ed folder)."""
    f = tmp / "blocker"
    f.write_text("a file, not a folder\n")
    return f


def _observation_model_file(tmp: Path, mutate: Callable[[dict], None]) -> Path:
    data = default_observation_model(get_vocabulary("paper")).to_dict()
    mutate(data)
    path = tmp / "model.json"
    path.write_text(json.dumps(data))  # allow_nan: writes NaN literally
    return path


def _nan_bin_probs(data: dict) -> None:
    data["attributes"][0]["bin_probs"] = [float("nan")] * len(data["attributes"][0]["bin_probs"])


def _huge_int(tmp: Path) -> Path:
    path = tmp / "huge.json"
    path.write_text('{"format": "vlmsearch.calibration", "n": ' + "9" * 5000 + "}")
    return path


def _deep(tmp: Path) -> Path:
    path = tmp / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    return path


def _not_sqlite(tmp: Path) -> Path:
    path = tmp / "notes.sqlite"
    path.write_text("my notes, not a cache\n")
    return path


def _foreign_sqlite(tmp: Path) -> Path:
    path = tmp / "app.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("CREATE TABLE people (name TEXT)")
    return path


def _image(tmp: Path, width: int, height: int) -> Path:
    path = tmp / f"big{width}.png"
    path.write_bytes(png_header(width, height))
    return path


def _finished_search_study(tmp: Path) -> Path:
    out = tmp / "search"
    assert main([*SEARCH, "--out", str(out)]) == 0
    return out


def _bad_trial_log(tmp: Path) -> Path:
    out = _finished_search_study(tmp)
    with open(out / "trials.jsonl", "a") as fh:
        fh.write(json.dumps({"condition": "random", "steps": 3}) + "\n")  # no "trial" key
    return out


def _toml(tmp: Path, name: str, data: bytes) -> str:
    path = tmp / name
    path.write_bytes(data)
    return str(path)


def _deep_toml(tmp: Path) -> str:
    return _toml(tmp, "deep.toml", b"x = " + b"[" * 50_000 + b"]" * 50_000 + b"\n")


def _latin1_toml(tmp: Path) -> str:
    return _toml(tmp, "latin1.toml", 'name = "café"\n'.encode("latin-1"))


def _fifo(tmp: Path, name: str) -> str:
    """A named pipe with no writer: opening it for reading would block forever."""
    path = tmp / name
    os.mkfifo(path)
    return str(path)


def _dev_zero(tmp: Path, name: str) -> str:
    """A link to /dev/zero under a name the command accepts (reading it never ends)."""
    path = tmp / name
    path.symlink_to("/dev/zero")
    return str(path)


def _episode_vocabulary(path: str) -> list[str]:
    return ["episode", "--preset", "quick", "--set", f"world.vocabulary={path}"]


def _stop_calibration(tmp: Path, path: str) -> list[str]:
    argv = [*SEARCH[:-5], "--stop", "risk:0.05", "--stop-calibration", path]
    return [*argv, "--conditions", "random", "--out", str(tmp / "s")]


def _search_set(tmp: Path, *sets: str) -> list[str]:
    return [*SEARCH, *(a for s in sets for a in ("--set", s)), "--out", str(tmp / "s")]


def _folder(tmp: Path, name: str) -> Path:
    (tmp / name).mkdir()
    return tmp / name


def _out_file(tmp: Path) -> Path:
    f = tmp / "results.txt"
    f.write_text("not a folder\n")
    return f


#: A count prior no grid holds (its probabilities overflow), under the unknown-count mode.
_HUGE_PRIOR = [
    "--set",
    "search.candidate_count=unknown",
    "--set",
    "search.count_prior=poisson:1e308",
]

# -- issue 25 section 4b helpers ------------------------------------------------------------

STOP_STUDY = ["stop-study", "--preset", "quick", "--conditions", "random", "--trials", "1"]
STOP_STUDY += ["--episodes", "20", "--no-progress"]


def _foreign_calibration_folder(tmp: Path) -> Path:
    """A stop-study folder whose calibration study folder (stop/random.study/) is another
    kind of study's."""
    out = tmp / "ss"
    (out / "stop" / "random.study").mkdir(parents=True)
    config = {"study": "search", "preset": None}
    (out / "stop" / "random.study" / "config.json").write_text(json.dumps(config))
    return out


def _stop_file(tmp: Path, **fields: object) -> Path:
    data = {"format": "vlmsearch.stop-calibration", "format_version": 1, "eps": 0.05}
    data.update({"delta": 0.1, "lam": 0.9, "setting": {}, "evidence": {}, **fields})
    path = tmp / "stop.json"
    path.write_text(json.dumps(data))
    return path


def _search_with_stop_file(t: Path, stop: str, **fields: object) -> list[str]:
    return [*SEARCH[:-5], "--stop", stop, "--stop-calibration", str(_stop_file(t, **fields)),
            "--conditions", "random", "--out", str(t / "s")]  # fmt: skip


def _sweep(t: Path, *grid: str) -> list[str]:
    argv = ["sweep", "--preset", "quick", "--conditions", "random", "--trials", "1"]
    for item in grid:
        argv += ["--grid", item]
    return [*argv, "--no-progress", "--out", str(t / "sw")]


def _values(n: int, start: int = 16) -> str:
    return ",".join(str(start + i) for i in range(n))


#: name -> (setup(tmp) -> argv, a phrase the error line must contain).
CASES: dict[str, tuple[Callable[[Path], list[str]], str]] = {
    # negative and huge seeds
    "render negative seed": (
        lambda t: ["render", "red triangle", "--seed", "-1", "-o", str(t / "x.png")],
        "--seed",
    ),
    "scenario negative seed": (lambda t: ["scenario", "--seed", "-1"], "--seed"),
    "demo negative seed": (lambda t: ["demo", "--seed", "-3", "--out", str(t / "d")], "--seed"),
    "search-study huge seed": (
        lambda t: [*SEARCH, "--seed", "9" * 23, "--out", str(t / "s")],
        "--seed",
    ),
    # --out that is a regular file, or below one (unwritable)
    "render out below a file": (
        lambda t: ["render", "red triangle", "-o", str(_blocker(t) / "x.png")],
        "--out",
    ),
    "render out is a folder": (
        lambda t: ["render", "red triangle", "-o", str(_folder(t, "dir.png"))],
        "folder",
    ),
    "demo out is a file": (lambda t: ["demo", "--out", str(_out_file(t))], "not a folder"),
    "demo out below a file": (lambda t: ["demo", "--out", str(_blocker(t) / "d")], "--out"),
    "search-study out is a file": (
        lambda t: [*SEARCH, "--out", str(_out_file(t))],
        "not a folder",
    ),
    "search-study out below a file": (
        lambda t: [*SEARCH, "--out", str(_blocker(t) / "s")],
        "--out",
    ),
    "reproduce out is a file": (
        lambda t: ["reproduce", "--quick", "--out", str(_out_file(t))],
        "not a folder",
    ),
    "sweep out is a file": (
        lambda t: ["sweep", "--grid", "sensor.p_detect=0.5,0.9", "--out", str(_out_file(t))],
        "not a folder",
    ),
    "fit-preset out is a file": (
        lambda t: ["fit-preset", "--out", str(_out_file(t))],
        "not a folder",
    ),
    "stop-study out is a file": (
        lambda t: ["stop-study", "--out", str(_out_file(t))],
        "not a folder",
    ),
    "calibrate-stop out below a file": (
        lambda t: ["calibrate-stop", "--out", str(_blocker(t) / "stop.json")],
        "--out",
    ),
    "calibrate-stop out is a folder": (
        lambda t: ["calibrate-stop", "--out", str(t)],
        "folder",
    ),
    # --cache
    "search-study cache below a file": (
        lambda t: [*SEARCH, "--cache", str(_blocker(t) / "c.sqlite"), "--out", str(t / "s")],
        "--cache",
    ),
    "ask cache below a file": (
        lambda t: ["ask", str(_image(t, 16, 16)), "--cache", str(_blocker(t) / "c.sqlite")],
        "--cache",
    ),
    "ask cache is not sqlite": (
        lambda t: ["ask", str(_image(t, 16, 16)), "--cache", str(_not_sqlite(t))],
        "not a vlmsearch response cache",
    ),
    "search-study cache is a foreign database": (
        lambda t: [*SEARCH, "--cache", str(_foreign_sqlite(t)), "--out", str(t / "s")],
        "not a vlmsearch response cache",
    ),
    # episode --trace
    "episode trace is a folder": (
        lambda t: ["episode", "--preset", "quick", "--trace", str(_folder(t, "t.jsonl"))],
        "--trace",
    ),
    "episode trace below a file": (
        lambda t: ["episode", "--preset", "quick", "--trace", str(_blocker(t) / "t.jsonl")],
        "--trace",
    ),
    "episode trace not jsonl": (
        lambda t: ["episode", "--preset", "quick", "--trace", str(t / "t.json")],
        ".jsonl",
    ),
    # hostile calibration and trace files
    "calibration with a 5000-digit integer": (
        lambda t: ["episode", "--preset", "quick", "--calibration", str(_huge_int(t))],
        "calibration file",
    ),
    "calibration nested 100 000 deep": (
        lambda t: ["episode", "--preset", "quick", "--calibration", str(_deep(t))],
        "calibration file",
    ),
    "search-study calibration nested deep": (
        lambda t: [*SEARCH, "--calibration", str(_deep(t)), "--out", str(t / "s")],
        "calibration file",
    ),
    "NaN bin_probs in an observation model": (
        lambda t: [
            "episode",
            "--preset",
            "quick",
            "--calibration",
            str(_observation_model_file(t, _nan_bin_probs)),
        ],
        "bin_probs",
    ),
    "stop calibration with a 5000-digit integer": (
        lambda t: [
            *SEARCH[:-5],
            "--stop",
            "risk:0.05",
            "--stop-calibration",
            str(_huge_int(t)),
            "--conditions",
            "random",
            "--out",
            str(t / "s"),
        ],
        "stop-calibration file",
    ),
    "replay a trace with a 5000-digit integer": (
        lambda t: ["replay", str(_huge_int(t).rename(t / "h.jsonl")), "--html", str(t / "r.html")],
        "h.jsonl",
    ),
    # ask: images over the limits
    "ask image over the bomb limit": (
        lambda t: ["ask", str(_image(t, 50_000, 50_000))],
        "image",
    ),
    "ask image over the server's cap": (
        lambda t: ["ask", str(_image(t, 6_000, 6_000))],
        "at most",
    ),
    # a study folder with a broken log, or of another kind
    "trials.jsonl line without the key fields": (
        lambda t: [*SEARCH, "--out", str(_bad_trial_log(t))],
        "not a trial record",
    ),
    "interface-study into a search-study folder": (
        lambda t: [
            "interface-study",
            "--n-targets",
            "4",
            "--interfaces",
            "direct-score",
            "--no-progress",
            "--out",
            str(_finished_search_study(t)),
        ],
        "holds a search study",
    ),
    "sweep into a search-study folder": (
        lambda t: [
            "sweep",
            "--grid",
            "sensor.p_detect=0.5,0.9",
            "--preset",
            "quick",
            "--trials",
            "1",
            "--out",
            str(_finished_search_study(t)),
        ],
        "holds a search study",
    ),
    # arguments checked before any work
    "reproduce bogus executor": (
        lambda t: ["reproduce", "--quick", "--executor", "bogus", "--out", str(t / "r")],
        "bogus",
    ),
    "search-study bogus executor": (
        lambda t: [*SEARCH, "--executor", "bogus", "--out", str(t / "s")],
        "bogus",
    ),
    "calibrate too few targets": (
        lambda t: ["calibrate", "--n-targets", "2", "--out", str(t / "c.json")],
        "too few",
    ),
    "blur nan": (
        lambda t: ["render", "red triangle", "--blur", "nan", "-o", str(t / "x.png")],
        "not a number in [0, 1]",
    ),
    "fps nan": (
        lambda t: ["episode", "--preset", "quick", "--fps", "nan", "--gif", str(t / "a.gif")],
        "not a number",
    ),
    "cost prompt without a terminal": (
        lambda t: [
            "interface-study",
            "--backend",
            "openai",
            "--base-url",
            "http://127.0.0.1:9/v1",
            "--n-targets",
            "3",
            "--no-progress",
            "--out",
            str(t / "i"),
        ],
        "pass --yes",
    ),
    # --- issue 25 section 2: results that claim what they are (validate before writing) ---
    # a setting only a world can check (the count prior on this grid) fails before the first
    # file of every study command: before, config.json and .lock were left behind and the
    # corrected rerun was refused as "a different study"
    "search-study count prior overflows": (
        lambda t: [*SEARCH, *_HUGE_PRIOR, "--out", str(t / "s")],
        "prior",
    ),
    "sweep count prior overflows": (
        lambda t: [
            "sweep",
            "--preset",
            "quick",
            "--grid",
            "search.count_prior=poisson:1e308",
            "--set",
            "search.candidate_count=unknown",
            "--conditions",
            "random",
            "--trials",
            "1",
            "--no-calibrate",
            "--executor",
            "serial",
            "--no-progress",
            "--out",
            str(t / "w"),
        ],
        "prior",
    ),
    "count-study count prior overflows": (
        lambda t: [
            "count-study",
            "--preset",
            "quick",
            "--set",
            "search.count_prior=poisson:1e308",
            "--truths",
            "6",
            "--modes",
            "unknown",
            "--trials",
            "1",
            "--executor",
            "serial",
            "--no-progress",
            "--out",
            str(t / "c"),
        ],
        "prior",
    ),
    "stop-study count prior overflows": (
        lambda t: [
            "stop-study",
            "--preset",
            "quick",
            *_HUGE_PRIOR,
            "--conditions",
            "coverage",
            "--trials",
            "1",
            "--episodes",
            "30",
            "--no-progress",
            "--out",
            str(t / "p"),
        ],
        "prior",
    ),
    "team-study count prior overflows": (
        lambda t: [
            "team-study",
            "--preset",
            "quick",
            *_HUGE_PRIOR,
            "--robots",
            "1,2",
            "--sharing",
            "full",
            "--planning",
            "coordinated",
            "--seeds",
            "1",
            "--out",
            str(t / "m"),
        ],
        "prior",
    ),
    "team-study into a search study": (
        lambda t: [
            "team-study",
            "--preset",
            "quick",
            "--robots",
            "1",
            "--seeds",
            "1",
            "--out",
            str(_finished_search_study(t)),
        ],
        "holds a search study",
    ),
    "stop-study into a search study": (
        lambda t: [
            "stop-study",
            "--preset",
            "quick",
            "--conditions",
            "coverage",
            "--trials",
            "1",
            "--episodes",
            "30",
            "--out",
            str(_finished_search_study(t)),
        ],
        "holds a search study",
    ),
    # --- end of section 2 ---
    # --- issue 25 section 3: traces are untrusted (replay validates every field) ---
    "trace alpha is a string": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "planner_params", "alpha", XSS))),
        "planner_params.alpha",
    ),
    "trace t_max is a string": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "preset", "search", "t_max", XSS))),
        "preset.search.t_max",
    ),
    "trace result steps is a string": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "result", "steps", XSS))),
        "result.steps",
    ),
    "trace candidate id is a string": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "scenario", "candidates", 0, "id", XSS))),
        "scenario candidate 0 id",
    ),
    "trace seed is a string": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "seed", "3"))),
        "seed",
    ),
    "trace planner is a list": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "planner", [XSS]))),
        "planner",
    ),
    "trace description is a number": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "task", "description_text", 7))),
        "task.description_text",
    ),
    "trace vocabulary value is a number": (
        lambda t: _replay(
            _episode_trace(t, _set_in(0, "task", "vocabulary", "families", "color", 0, 1))
        ),
        "task.vocabulary.families.color",
    ),
    "trace target id off the list": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "scenario", "target_id", 99))),
        "scenario.target_id",
    ),
    "trace query error is a number": (
        lambda t: _replay(_episode_trace(t, _first_query("error", 5))),
        "query error",
    ),
    "trace distribution too short": (
        lambda t: _replay(_episode_trace(t, _first_query("distributions", {"color": [1.0]}))),
        "fit the vocabulary",
    ),
    "trace pi above 1": (
        lambda t: _replay(_episode_trace(t, _set_in(1, "posterior", "undiscovered", 5))),
        "posterior undiscovered",
    ),
    "trace move of five cells": (
        lambda t: _replay(_episode_trace(t, _set_in(1, "move", [5, 5]))),
        "move",
    ),
    "trace NaN entropy": (
        lambda t: _replay(_episode_trace(t, _set_in(1, "H_sp", float("nan")))),
        "NaN or Infinity",
    ),
    "trace width 1e9": (
        lambda t: _replay(_episode_trace(t, _set_in(0, "preset", "world", "width", 10**9))),
        "preset.world.width",
    ),
    "trace image size 1e6 (gif)": (
        lambda t: _replay(
            _episode_trace(t, _set_in(0, "preset", "world", "image_size", 10**6)), "--gif"
        ),
        "preset.world.image_size",
    ),
    "team trace string position": (
        lambda t: _replay(_team_trace(t, _set_in(1, "positions", 0, ["a", "b"]))),
        "robot position",
    ),
    "team trace string position (gif)": (
        lambda t: _replay(_team_trace(t, _set_in(1, "positions", 0, ["a", "b"])), "--gif"),
        "robot position",
    ),
    "team trace width 1e9": (
        lambda t: _replay(_team_trace(t, _set_in(0, "scenario", "width", 10**9))),
        "scenario.width",
    ),
    "team trace bad occupancy": (
        lambda t: _replay(_team_trace(t, _set_in(2, "occupancy", "AAAA"))),
        "occupancy",
    ),
    "team trace radius x": (
        lambda t: _replay(_team_trace(t, _set_in(0, "preset", "sensor", "radius", "x"))),
        "preset.sensor.radius",
    ),
    "team trace radius x (gif)": (
        lambda t: _replay(_team_trace(t, _set_in(0, "preset", "sensor", "radius", "x")), "--gif"),
        "preset.sensor.radius",
    ),
    "team trace NaN (html)": (
        lambda t: _replay(_team_trace(t, _set_in(1, "H_sp", float("nan")))),
        "NaN",
    ),
    "team trace posterior label": (
        lambda t: _replay(_team_trace(t, _set_in(1, "posterior", 0, 0, XSS))),
        "posterior cell",
    ),
    "team trace pi above 1": (
        lambda t: _replay(_team_trace(t, _set_in(1, "pi_empty", 2.0))),
        "pi_empty",
    ),
    "team trace title field is a list": (
        lambda t: _replay(_team_trace(t, _set_in(0, "result", "sharing", [XSS]))),
        "result.sharing",
    ),
    "team trace path off the grid": (
        lambda t: _replay(_team_trace(t, _set_in(1, "paths", 0, [[99, 99]]))),
        "a path cell",
    ),
    # --- end of section 3 ---
    # --- issue 25 section 4: one line and exit 2, never a traceback, never a hang ---
    # 4a
    "vocabulary TOML nested 50 000 deep": (
        lambda t: _episode_vocabulary(_deep_toml(t)),
        "cannot read vocabulary",
    ),
    "vocabulary TOML not UTF-8": (
        lambda t: _episode_vocabulary(_latin1_toml(t)),
        "is not UTF-8 text",
    ),
    "sweep over a vocabulary TOML not UTF-8": (
        lambda t: [
            *["sweep", "--preset", "quick", "--trials", "1", "--conditions", "random"],
            *["--no-calibrate", "--no-progress", "--executor", "serial"],
            *["--grid", f"world.vocabulary=paper,{_latin1_toml(t)}", "--out", str(t / "sw")],
        ],
        "is not UTF-8 text",
    ),
    "vocabulary file is /dev/zero": (
        lambda t: _episode_vocabulary(_dev_zero(t, "zero.toml")),
        "not a regular file",
    ),
    "vocabulary file is a FIFO": (
        lambda t: _episode_vocabulary(_fifo(t, "fifo.toml")),
        "not a regular file",
    ),
    "vocabulary file over 1 MiB": (
        lambda t: _episode_vocabulary(_toml(t, "big.toml", b"# " + b"x" * 2**20 + b"\n")),
        "larger than 1 MiB",
    ),
    "parse with a FIFO vocabulary": (
        lambda t: ["parse", "red", "--vocabulary", _fifo(t, "v.toml")],
        "not a regular file",
    ),
    "stop-calibration file is /dev/zero": (
        lambda t: _stop_calibration(t, "/dev/zero"),
        "not a regular file",
    ),
    "stop-calibration file is a FIFO": (
        lambda t: _stop_calibration(t, _fifo(t, "stop.json")),
        "not a regular file",
    ),
    "calibration file is /dev/zero": (
        lambda t: ["episode", "--preset", "quick", "--calibration", "/dev/zero"],
        "not a regular file",
    ),
    "replay a FIFO trace": (
        lambda t: ["replay", _fifo(t, "t.jsonl"), "--html", str(t / "r.html")],
        "not a regular file",
    ),
    "ask with a FIFO cache": (
        lambda t: ["ask", str(_image(t, 16, 16)), "--cache", _fifo(t, "c.sqlite")],
        "not a regular file",
    ),
    "search-study with a FIFO cache": (
        lambda t: [*SEARCH, "--cache", _fifo(t, "c.sqlite"), "--out", str(t / "s")],
        "not a regular file",
    ),
    "ask about a FIFO image": (
        lambda t: ["ask", _fifo(t, "img.png")],
        "not a regular file",
    ),
    "budget k = 1e30": (
        lambda t: _search_set(t, "search.query_policy=budget:k=1e30"),
        "k must be at most 10000",
    ),
    "budget k = 10^6": (
        lambda t: _search_set(t, "search.query_policy=budget:k=1000000"),
        "k must be at most 10000",
    ),
    "n_candidates_range up to 10^20": (
        lambda t: _search_set(t, "world.n_candidates_range=2,99999999999999999999"),
        "n_candidates_range HI must be at most 10000",
    ),
    "world.width 10^9": (
        lambda t: _search_set(t, "world.width=1000000000"),
        "world.width must be at most 1024",
    ),
    "world.width 1e20": (lambda t: _search_set(t, "world.width=1e20"), "world.width=1e20"),
    "sensor.radius 10^6": (
        lambda t: _search_set(t, "sensor.radius=1000000"),
        "sensor.radius must be at most 16",
    ),
    "search.t_max 1e26": (lambda t: _search_set(t, "search.t_max=1e26"), "search.t_max=1e26"),
    "search.t_max 10^26": (
        lambda t: _search_set(t, "search.t_max=" + "1" + "0" * 26),
        "search.t_max must be at most 100000",
    ),
    "horizon 7 with radius 4": (
        lambda t: _search_set(t, "search.horizon=7", "sensor.radius=4"),
        "lower the horizon or radius",
    ),
    "team.robots 10^6": (
        lambda t: ["episode", "--preset", "quick", "--set", "team.robots=1000000"],
        "team.robots must be at most 64",
    ),
    "count prior poisson:1e308": (
        lambda t: _search_set(
            t, "search.candidate_count=unknown", "search.count_prior=poisson:1e308"
        ),
        "the mean must be at most 10000",
    ),
    "count prior uniform up to 10^20": (
        lambda t: _search_set(
            t, "search.candidate_count=unknown", "search.count_prior=uniform:1,99999999999999999999"
        ),
        "HI must be at most 10000",
    ),
    "vlm.overconfidence 1e300": (
        lambda t: _search_set(t, "vlm.overconfidence=1e300"),
        "vlm.overconfidence must be a finite number",
    ),
    "sweep over a huge grid side": (
        lambda t: [
            *["sweep", "--preset", "quick", "--trials", "1", "--conditions", "random"],
            *["--no-calibrate", "--no-progress", "--executor", "serial"],
            *["--grid", "world.width=12,5000", "--out", str(t / "sw")],
        ],
        "world.width must be at most 1024",
    ),
    # 4b
    "stop-study calibration folder of another study": (
        lambda t: [*STOP_STUDY, "--out", str(_foreign_calibration_folder(t))],
        "calibrate-stop",
    ),
    "stop calibration evidence a list": (
        lambda t: _search_with_stop_file(t, "risk:0.05", evidence=[1, 2]),
        "evidence is not an object",
    ),
    "stop calibration evidence a string": (
        lambda t: _search_with_stop_file(t, "risk:0.05", evidence="abc"),
        "evidence is not an object",
    ),
    "stop calibration evidence a number": (
        lambda t: _search_with_stop_file(t, "risk:0.05", evidence=5),
        "evidence is not an object",
    ),
    "stop calibration at_lam a list": (
        lambda t: _search_with_stop_file(t, "risk:0.05", evidence={"at_lam": [1]}),
        "at_lam",
    ),
    "stop calibration format_version true": (
        lambda t: _search_with_stop_file(t, "risk:0.05", format_version=True),
        "unsupported version True",
    ),
    "threshold stop with a stop-calibration file": (
        lambda t: _search_with_stop_file(t, "threshold:0.9"),
        "--stop-calibration applies only to --stop risk:EPS",
    ),
    "risk stop with lam and a stop-calibration file": (
        lambda t: _search_with_stop_file(t, "risk:eps=0.05:lam=0.9"),
        "does not read it",
    ),
    "parse a word in another script": (
        lambda t: ["parse", "красный triangle"],
        "unknown word 'красный'",
    ),
    "parse a fullwidth unknown word": (
        lambda t: ["parse", "red ｗｏｂｂｌｙ triangle"],
        "unknown word 'wobbly'",
    ),
    "episode blank --set world.description": (
        lambda t: ["episode", "--preset", "quick", "--set", "world.description="],
        "world.description= is blank",
    ),
    "search-study blank --set world.description": (
        lambda t: [*SEARCH, "--set", "world.description=  ", "--out", str(t / "s")],
        "world.description= is blank",
    ),
    "sweep 5 axes x 50 values (312 M cells, counted not built)": (
        lambda t: [
            *_sweep(
                t,
                *(
                    f"{k}={_values(50)}"
                    for k in (
                        "world.width",
                        "world.height",
                        "search.horizon",
                        "sensor.radius",
                        "world.image_size",
                    )
                ),
            ),
            "--yes",
        ],
        "312500000 grid cells; at most 10000",
    ),
    "sweep of 10 000 calibrations without --yes": (
        lambda t: _sweep(
            t,
            *(
                f"{k}={_values(10)}"
                for k in ("world.width", "world.height", "search.horizon", "world.image_size")
            ),
        ),
        "10000 per-cell calibrations",
    ),
    "sweep of a million trials even with --yes": (
        lambda t: [
            *_sweep(t, f"world.width={_values(100)}", f"world.height={_values(100)}"),
            "--trials",
            "101",
            "--yes",
            "--no-calibrate",
        ],
        "at most 1000000",
    ),
    "sweep --grid trials": (lambda t: _sweep(t, "trials=1,2"), "--trials sets the trials"),
    "sweep --grid team.robots": (
        lambda t: _sweep(t, "team.robots=1,2"),
        "not a field a sweep can vary",
    ),
    "sweep 0.4 and 0.40": (lambda t: _sweep(t, "sensor.p_detect=0.4,0.40"), "are one value"),
    "sweep a pair key with a non-pair": (
        lambda t: _sweep(t, "world.start=2,3"),
        "is not a pair; write world.start=2:3,5:5",
    ),
    # --- end of section 4 ---
}


@pytest.mark.parametrize("case", list(CASES))
def test_mistake_is_one_line_exit_2_and_touches_nothing(
    case: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    setup, phrase = CASES[case]
    argv = setup(tmp_path)
    capsys.readouterr()
    before = snapshot(tmp_path)
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    if case == "cost prompt without a terminal":
        err = err[1:]  # the first line says what the study would send, and its cost
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("vlmsearch: error: "), err
    assert phrase in err[0], err[0]
    assert "Traceback" not in err[0]
    assert snapshot(tmp_path) == before  # nothing changed, renamed, added or left behind


def test_should_be_le_1_is_not_the_message_for_nan(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", "red triangle", "--blur", "nan", "-o", "x.png"]) == 2
    assert "less than or equal" not in one_error(capsys)


def test_mp4_without_pyav_names_the_video_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(__import__("sys").modules, "av", None)  # import av now fails
    assert main(["episode", "--preset", "quick", "--mp4", str(tmp_path / "a.mp4")]) == 2
    line = one_error(capsys)
    assert "vlmsearch[video]" in line and "pip install av" not in line
    assert not list(tmp_path.iterdir())


def test_workers_past_the_cores_warn_and_still_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [*SEARCH[:-3], "--workers", "4096", "--no-progress", "--out", str(tmp_path / "s")]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "vlmsearch: warning: --workers 4096 is more than the" in err


def test_old_flag_spellings_still_work(tmp_path: Path) -> None:
    png = tmp_path / "old.png"
    assert main(["render", "red triangle", "--output", str(png)]) == 0 and png.exists()
    trace = tmp_path / "t.jsonl"
    assert main(["episode", "--preset", "quick", "--seed", "1", "--trace", str(trace)]) == 0
    gif = tmp_path / "a.gif"
    argv = ["replay", str(trace), "--gif", str(gif), "--max-frames", "3", "--no-images"]
    assert main([*argv, "--stride", "5"]) == 0 and gif.exists()
    assert main([*argv, "--frame-stride", "5"]) == 0


def test_out_and_frame_stride_are_the_spellings_everywhere(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from vlmsearch.cli import COMMANDS, Group

    main(["--help"])
    paths = [[n] for n, e in COMMANDS.items() if not isinstance(e, Group)]
    paths += [[n, s] for n, e in COMMANDS.items() if isinstance(e, Group) for s in e.commands]
    for name in paths:
        capsys.readouterr()
        assert main([*name, "--help"]) == 0
        text = capsys.readouterr().out
        assert "--output" not in text and "--stride " not in text, name
        if "--out" in text.replace("--out-", ""):
            assert "-o" in text, name


def test_one_seed_is_one_world_everywhere(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vlmsearch.config import get_preset
    from vlmsearch.world.simulator import World

    seed = 5
    truth = World(get_preset("paper"), seed).scenario.to_dict()
    assert main(["scenario", "--seed", str(seed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == truth
    assert main(["demo", "--seed", str(seed), "--out", str(tmp_path / "d")]) == 0
    assert json.loads((tmp_path / "d" / "scenario.json").read_text()) == truth
    capsys.readouterr()
    trace = tmp_path / "t.jsonl"
    args = ["episode", "--seed", str(seed), "--planner", "random", "--json", "--trace"]
    assert main([*args, str(trace)]) == 0
    out = capsys.readouterr().out.strip().splitlines()[0]
    assert json.loads(out)["target_id"] == truth["target_id"]
    header = json.loads(trace.read_text().splitlines()[0])
    assert header["scenario"]["candidates"] == truth["candidates"]


def test_piped_answer_to_the_cost_prompt_still_counts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setattr("sys.stdin", io.StringIO("no\n"))
    args = ["interface-study", "--backend", "openai", "--base-url", "http://127.0.0.1:9/v1"]
    assert main([*args, "--n-targets", "3", "--no-progress", "--out", str(tmp_path / "i")]) == 130
    assert "aborted" in capsys.readouterr().err


def test_python_dash_m_vlmsearch() -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "vlmsearch", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and done.stdout.startswith("vlmsearch ")


def test_image_within_the_cap_is_still_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from PIL import Image

    from vlmsearch.world import render

    img = render({"color": "red", "shape": "circle", "pattern": "solid"}, np.random.default_rng(0))
    Image.fromarray(img).save(tmp_path / "ok.png")
    assert main(["ask", str(tmp_path / "ok.png"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["argmax"]["color"] == "red"


# --- issue 25 section 3 helpers: hostile traces (module-level caches: one episode each) ---

XSS = '<img src=x onerror="window.__pwned=1"></script><script>window.__pwned=1</script>'
_TRACES: dict[str, list[dict]] = {}


#: A trace in the former unversioned team layout, as the former team loop wrote it.
LEGACY_TEAM_TRACE = Path(__file__).parent / "fixtures" / "legacy" / "team_trace_unversioned.jsonl"


def _records(kind: str) -> list[dict]:
    """The records of a short episode trace (made once) or of the legacy team trace."""
    if kind not in _TRACES:
        if kind == "episode":
            from vlmsearch.config import get_preset
            from vlmsearch.episode import run_episode, trace_records

            quick = get_preset("quick")
            r = run_episode(quick, "eig", {"alpha": 0.5, "beta": 0.5}, 2, record_trace=True)
            _TRACES[kind] = json.loads(json.dumps(trace_records(r)))
        else:
            text = LEGACY_TEAM_TRACE.read_text(encoding="utf-8")
            _TRACES[kind] = [json.loads(line) for line in text.splitlines()]
    return json.loads(json.dumps(_TRACES[kind]))  # a fresh copy to mutate


def _write_trace(tmp: Path, kind: str, mutate: Callable[[list[dict]], object]) -> Path:
    recs = _records(kind)
    mutate(recs)
    path = tmp / f"{kind}.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))  # NaN written literally
    return path


def _episode_trace(tmp: Path, mutate: Callable[[list[dict]], object]) -> Path:
    return _write_trace(tmp, "episode", mutate)


def _team_trace(tmp: Path, mutate: Callable[[list[dict]], object]) -> Path:
    return _write_trace(tmp, "team", mutate)


def _set_in(line: int, *path_and_value: object) -> Callable[[list[dict]], None]:
    """Set records[line][k1][k2]... = value (the last argument)."""
    *keys, value = path_and_value

    def f(recs: list[dict]) -> None:
        node: object = recs[line]
        for k in keys[:-1]:
            node = node[k]  # type: ignore[index]
        node[keys[-1]] = value  # type: ignore[index]

    return f


def _first_query(key: str, value: object) -> Callable[[list[dict]], None]:
    def f(recs: list[dict]) -> None:
        step = next(r for r in recs[1:] if r["queries"])
        step["queries"][0][key] = value

    return f


def _replay(trace: Path, flag: str = "--html") -> list[str]:
    out = trace.with_name("out.html" if flag == "--html" else "out.gif")
    return ["replay", str(trace), flag, str(out), "--no-images"]
