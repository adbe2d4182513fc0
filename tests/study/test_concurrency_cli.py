"""Bad client options (--concurrency, --rpm, --tpm, --capabilities, serve's provider
flags): one line, exit code 2, nothing written, for every command that takes them."""

from __future__ import annotations

from pathlib import Path

import pytest

from vlmsearch.cli import main
from vlmsearch.cli.client import _CAP
from vlmsearch.study.concurrency import MAX_CONCURRENCY

REMOTE = ["--backend", "openai", "--model", "m", "--base-url", "http://127.0.0.1:9/v1"]


def _argv(command: str, out: Path) -> list[str]:
    return {
        "search-study": ["search-study", "--preset", "quick", "--out", str(out), *REMOTE],
        "interface-study": ["interface-study", "--out", str(out), *REMOTE],
        "calibrate": ["calibrate", "--out", str(out / "calibration.json"), *REMOTE],
        "reproduce": ["reproduce", "--quick", "--out", str(out), *REMOTE],
    }[command]


COMMANDS = ("search-study", "interface-study", "calibrate", "reproduce")

BAD = {
    "concurrency 0": (["--concurrency", "0"], "--concurrency must be an integer in [1, 256]"),
    "concurrency above the cap": (["--concurrency", "257"], "--concurrency"),
    "concurrency not a number": (["--concurrency", "many"], "--concurrency"),
    "rpm 0": (["--rpm", "0"], "--rpm"),
    "rpm negative": (["--rpm", "-3"], "--rpm"),
    "rpm nan": (["--rpm", "nan"], "--rpm"),
    "tpm 0": (["--tpm", "0"], "--tpm"),
    "tpm nan": (["--tpm", "nan"], "--tpm"),
    "unknown capability": (["--capabilities", "no-n,no-vision"], "unknown capability 'no-vision'"),
    "empty capabilities": (["--capabilities", " "], "--capabilities needs"),
}


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("vlmsearch: error: ")
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", list(BAD))
def test_bad_client_option_is_one_line_exit_2(
    command: str, case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flags, words = BAD[case]
    out = tmp_path / "out"
    assert main([*_argv(command, out), *flags]) == 2
    assert words in _one_error_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--rpm", "60"], "remote backends"),
        (["--capabilities", "no-n"], "remote backend"),
        (["--concurrency", "4", "--executor", "ray"], "threads of one process"),
        (["--concurrency", "4", "--executor", "serial"], "threads of one process"),
    ],
)
def test_client_options_that_do_not_fit(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["search-study", "--preset", "quick", "--out", str(out), *argv]) == 2
    assert words in _one_error_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--latency-ms", "-1"], "--latency-ms"),
        (["--latency-ms", "nan"], "--latency-ms"),
        (["--jitter-ms", "-5"], "--jitter-ms"),
        (["--rpm", "0"], "--rpm"),
        (["--rpm", "nan"], "--rpm"),
        (["--preset", "nope"], "nope"),
    ],
)
def test_bad_serve_options(argv: list[str], words: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--port", "1", *argv]) == 2
    assert words in _one_error_line(capsys)


def test_the_documented_cap_is_the_enforced_one() -> None:
    assert _CAP == MAX_CONCURRENCY
