"""The paper search study against a slow, rate-limited server: concurrency and --rpm.

    .venv/bin/python benchmarks/bench_concurrency.py [--latency-ms 500] [--quick]

Starts `vlmsearch serve --preset paper --latency-ms 500` (the paper preset's embedded VLM
behind HTTP, every answer held 500 ms as a hosted VLM takes) and runs `vlmsearch
search-study` against it with the real openai client, each run as its own process (peak
memory = that process's max RSS):

1. concurrency 1 on a sample (2 conditions x 1 trial), extrapolated to the full study by
   its request count (seconds per request x requests of run 2); today's 2 worker
   processes would take half of that;
2. concurrency 64, the full paper study (7 conditions x 40 trials);
3. 2 worker processes x 32 episodes each (``--workers 2 --concurrency 32``), the full
   study again: both cores plan and talk;
4. concurrency 64 with ``--rpm 600`` against ``serve --rpm 600`` (429 + Retry-After past
   it) on a subset (7 conditions x `--rpm-trials`): achieved requests per second against
   the allowed 10/s, and failed trials (none allowed).

Prints one JSON object per run and a table; `--quick` shrinks every run (a smoke test).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import pandas as pd

VLMSEARCH = str(Path(sys.executable).with_name("vlmsearch"))
MODEL = "bench-vlm"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """`vlmsearch serve` in a child process on 127.0.0.1."""

    def __init__(self, *flags: str) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}/v1"
        argv = [VLMSEARCH, "serve", "--port", str(self.port), "--model-name", MODEL]
        argv += ["--preset", "paper"]  # the VLM the paper study asks in-process
        self.proc = subprocess.Popen(
            [*argv, "--log-level", "warning", *flags],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                self.health()
                return
            except OSError:
                time.sleep(0.2)
        self.proc.kill()
        raise RuntimeError("the server did not start")

    def health(self) -> dict[str, Any]:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/health", timeout=5) as r:
            return dict(json.load(r))

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.terminate()
        self.proc.wait(10)


def study(server: Server, out: Path, *flags: str) -> dict[str, Any]:
    """Run one search study in a child process: wall time, peak RSS, requests, retries."""
    argv = [VLMSEARCH, "search-study", "--out", str(out), "--backend", "openai"]
    argv += ["--model", MODEL, "--base-url", server.url, "--yes", "--no-progress", *flags]
    env = {**os.environ, "OPENAI_API_KEY": ""}
    before = server.health()
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    after = server.health()
    rc = os.waitstatus_to_exitcode(status)
    if rc != 0:
        err = proc.stderr.read().decode() if proc.stderr else ""
        raise RuntimeError(f"search-study failed ({rc}): {err[-500:]}")
    timing = pd.read_csv(out / "timing.csv")
    trials = pd.read_csv(out / "trials.csv")
    requests = int(timing["vlm_requests"].sum())
    retries = int(timing["vlm_retries"].sum())
    return {
        "trials": len(trials),
        "wall_s": round(wall, 1),
        "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),  # Linux: kB
        "requests": requests,
        "retries": retries,
        "requests_per_s": round((requests + retries) / wall, 2),
        "server_admitted": after.get("admitted", 0) - before.get("admitted", 0),
        "server_429": after.get("rate_limited", 0) - before.get("rate_limited", 0),
        "failed_queries": int(trials["failed_queries"].sum()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency-ms", type=float, default=500.0)
    ap.add_argument("--concurrency", type=int, default=64)
    ap.add_argument("--rpm", type=float, default=600.0)
    ap.add_argument("--rpm-trials", type=int, default=10, help="Trials per condition at --rpm.")
    ap.add_argument("--quick", action="store_true", help="Tiny runs (a smoke test).")
    ap.add_argument("--out", type=Path, default=None, help="Keep the study folders here.")
    args = ap.parse_args(argv)
    trials = ["--trials", "2"] if args.quick else []
    rpm_trials = ["--trials", "1" if args.quick else str(args.rpm_trials)]
    sample = ["--conditions", "random,eig:0.5:0.5", "--trials", "1"]
    lat = ["--latency-ms", f"{args.latency_ms:g}"]
    base = args.out or Path(tempfile.mkdtemp(prefix="bench-concurrency-"))
    rows: dict[str, dict[str, Any]] = {}
    with Server(*lat) as srv:
        rows["c1_sample"] = study(srv, base / "c1", "--executor", "serial", *sample)
        print(json.dumps({"run": "c1_sample", **rows["c1_sample"]}), flush=True)
        conc = ["--concurrency", str(args.concurrency)]
        rows[f"c{args.concurrency}"] = study(srv, base / "c64", *conc, *trials)
        print(json.dumps({"run": f"c{args.concurrency}", **rows[f"c{args.concurrency}"]}))
        half = ["--workers", "2", "--concurrency", str(max(1, args.concurrency // 2))]
        rows["w2"] = study(srv, base / "w2", *half, *trials)
        print(json.dumps({"run": "w2", **rows["w2"]}), flush=True)
    with Server(*lat, "--rpm", f"{args.rpm:g}") as srv:
        conc = ["--concurrency", str(args.concurrency), "--rpm", f"{args.rpm:g}"]
        r = study(srv, base / "rpm", *conc, *rpm_trials)
        r["allowed_per_s"] = args.rpm / 60.0
        r["share_of_allowed"] = round(r["requests_per_s"] / r["allowed_per_s"], 3)
        rows["rpm"] = r
        print(json.dumps({"run": "rpm", **r}), flush=True)
    full = rows[f"c{args.concurrency}"]
    s = rows["c1_sample"]
    c1_full = s["wall_s"] / max(1, s["requests"]) * full["requests"]
    print(
        f"\nconcurrency 1 (extrapolated from {s['trials']} trials, {s['requests']} requests): "
        f"{c1_full:.0f} s for the study's {full['requests']} requests "
        f"(2 worker processes: ~{c1_full / 2:.0f} s)"
    )
    print(
        f"concurrency {args.concurrency}: {full['wall_s']} s, {full['requests_per_s']} req/s, "
        f"peak {full['peak_rss_mb']} MB, {full['trials']} trials "
        f"({c1_full / full['wall_s']:.0f}x serial, {c1_full / 2 / full['wall_s']:.0f}x 2 workers)"
    )
    w = rows["w2"]
    print(
        f"2 processes x {args.concurrency // 2}: {w['wall_s']} s, {w['requests_per_s']} req/s, "
        f"peak {w['peak_rss_mb']} MB per process"
    )
    r = rows["rpm"]
    print(
        f"--rpm {args.rpm:g}: {r['requests_per_s']} req/s of {r['allowed_per_s']:g} allowed "
        f"({100 * r['share_of_allowed']:.0f} %), {r['retries']} retries, {r['server_429']} "
        f"429s, {r['trials']} trials, {r['failed_queries']} failed queries"
    )
    print(f"study folders: {base}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
