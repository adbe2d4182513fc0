"""What the looks a timed-out episode left untaken could still have told it (the ceiling).

For every trial of a study folder that timed out (`failure_class` ``timeout_*``) this script
re-runs the episode to its end (`vlmsearch.episode.start_episode` + `drive_episode`: the same
preset, planner and seed, checked against the trial's steps and queries), then takes, by
oracle (`TeamSearchEnv.look_from`: the robot is put on the cell, no move is counted), every
look the task's rules still allow: for every known candidate, every free cell that images it
(in view, within the imaging radius, `planning.macro.viewpoints`) it was not imaged from,
each visited until the sensor detects it (at most ``--attempts`` times), in rounds until no
new query is made. The beliefs fuse each look as in the episode. It writes per trial the
leader's π at the end of the episode, the highest π reached along the oracle looks (and
whether that leader is the target) and after all of them, and whether that reaches η.

A trial whose oracle looks cannot lift the leader to η could not have converged under any
planner and any T_max from the knowledge its episode had (the candidates it had found): its
timeout is a ceiling of the observation model and the query rule, not of the planner.

Usage: python docs/scale/ceiling.py STUDY_DIR [STUDY_DIR ...] [--out ceiling.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from vlmsearch.config import Preset
from vlmsearch.env.team import robot_name
from vlmsearch.episode import drive_episode, start_episode
from vlmsearch.planning.macro import viewpoints
from vlmsearch.world.visibility import visibility

FIELDS = (
    "study",
    "condition",
    "seed",
    "steps",
    "discovered",
    "n_candidates",
    "leader_is_target",
    "pi_end",
    "oracle_looks",
    "oracle_queries",
    "pi_max_oracle",
    "pi_after_oracle",
    "reaches_eta",
    "best_is_target",
)


def ceiling(study: Path, attempts: int) -> list[dict[str, object]]:
    config = json.loads((study / "config.json").read_text())
    preset = Preset.from_dict(config["preset"])
    conditions = {c["key"]: c for c in config["conditions"]}
    eta = float(preset.search.eta)
    rows = []
    with (study / "trials.csv").open() as f:
        trials = [r for r in csv.DictReader(f) if r["failure_class"].startswith("timeout")]
    lead = robot_name(0)
    for t in trials:
        seed = int(t["seed"])
        cond = conditions[t["condition"]]
        params = {str(k): v for k, v in cond["params"]}
        env, obs, team = start_episode(preset, cond["planner"], params, seed)
        drive_episode(env, obs, team)
        if team.steps != int(t["steps"]) or team.vlm_queries != int(t["vlm_queries"]):
            sys.exit(f"{study} {cond['key']} seed {seed}: the re-run differs from trials.csv")
        brain = team.brain_of(0)
        world = env.world
        target = world.scenario.target.cell
        leader, pi_end = brain.semantic.map_estimate()  # (None, 0.0): nothing found
        vis = visibility(world.floor_plan, preset.sensor.radius)
        ri = int(preset.sensor.imaging_radius)
        q0, looks, best = team.vlm_queries, 0, pi_end
        best_cell = leader
        for _ in range(10):  # rounds: a look may discover a candidate with looks of its own
            before = team.vlm_queries
            ids, pi, _ = brain.semantic.posterior()
            for j in np.argsort(-pi, kind="stable"):
                c = ids[int(j)]
                cells, _ = viewpoints(vis, c, ri, brain.queried_from.get(c, frozenset()))
                for vp in map(tuple, cells.tolist()):
                    for _ in range(attempts):
                        team.observe({lead: env.look_from(0, vp)})
                        looks += 1
                        top, p_top = brain.semantic.map_estimate()
                        if p_top > best:
                            best, best_cell = p_top, top
                        if vp in brain.queried_from.get(c, frozenset()):
                            break
            if team.vlm_queries == before:
                break
        _, p_after = brain.semantic.map_estimate()
        rows.append(
            {
                "study": str(study),
                "condition": cond["key"],
                "seed": seed,
                "steps": team.steps,
                "discovered": brain.semantic.n_discovered,
                "n_candidates": preset.world.n_candidates,
                "leader_is_target": leader == target,
                "pi_end": round(pi_end, 4),
                "oracle_looks": looks,
                "oracle_queries": team.vlm_queries - q0,
                "pi_max_oracle": round(best, 4),
                "pi_after_oracle": round(p_after, 4),
                "reaches_eta": best >= eta,
                "best_is_target": best_cell == target,
            }
        )
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="+", type=Path)
    ap.add_argument("--attempts", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("ceiling.csv"))
    args = ap.parse_args(argv)
    rows = [r for s in args.studies for r in ceiling(s, args.attempts)]
    with args.out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
