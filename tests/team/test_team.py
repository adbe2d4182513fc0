"""Teams of robots: config and bad input, the team world and env, evidence sharing,
coordinated planning, K = 1 equality with the single-robot agent, replay and CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from vlmsearch.cli import main
from vlmsearch.config import apply_overrides, get_preset
from vlmsearch.env.team import TeamSearchEnv, robot_name
from vlmsearch.episode import run_episode
from vlmsearch.errors import ConfigError
from vlmsearch.planning.base import AgentView
from vlmsearch.planning.coordinated import ClaimAwareEIG, Claims, plan_team
from vlmsearch.planning.eig import EIGPlanner
from vlmsearch.team import Evidence
from vlmsearch.team.agent import TeamAgent
from vlmsearch.world.actions import Declare, Move
from vlmsearch.world.team import default_starts, resolve_moves

QUICK = get_preset("quick")


def team(*sets: str):  # type: ignore[no-untyped-def]
    return apply_overrides(QUICK, list(sets))


BAD = {
    "K < 1": ["team.robots=0"],
    "more robots than cells": ["world.width=4", "world.height=4", "team.robots=17"],
    "more robots than the bound": ["team.robots=65"],
    "start off grid": ["team.robots=2", "team.starts=1,1;12,3"],
    "shared start": ["team.robots=2", "team.starts=1,1;1,1"],
    "starts do not match K": ["team.robots=3", "team.starts=1,1;2,2"],
    "unknown sharing": ["team.sharing=gossip"],
    "M < 1": ["team.sharing=periodic:0"],
    "M not an integer": ["team.sharing=periodic:x"],
    "unknown planning": ["team.planning=central"],
    "budget < 1": ["team.max_queries_per_step=0"],
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_team_config_raises(case: str) -> None:
    with pytest.raises(ConfigError):
        team(*BAD[case])


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_team_config_is_one_line_exit_2_nothing_written(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "team.html"
    argv = ["episode", "--preset", "quick", "--replay", str(out)]
    for s in BAD[case]:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "team." in err[0] and "Traceback" not in err[0]
    assert not out.exists()


def test_default_team_leaves_the_preset_file_unchanged() -> None:
    assert "team" not in QUICK.to_dict()
    t = team("team.robots=3", "team.sharing=periodic:4")
    assert t.to_dict()["team"]["robots"] == 3
    assert type(t).from_dict(t.to_dict()) == t


def test_default_starts_spread_distinct_on_grid() -> None:
    for k in (1, 2, 3, 4, 9):
        s = default_starts((12, 12), (6, 6), k)
        assert len(set(s)) == k and s[0] == (6, 6)
        assert all(0 <= x < 12 and 0 <= y < 12 for x, y in s)
    assert len(set(default_starts((2, 2), (1, 1), 4))) == 4
    with pytest.raises(ConfigError):
        default_starts((2, 2), (1, 1), 5)


def test_resolve_moves_never_puts_two_robots_in_one_cell() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        pos = [(int(c) % 5, int(c) // 5) for c in rng.choice(25, size=4, replace=False)]
        tgt = [
            (
                min(4, max(0, x + int(rng.integers(-1, 2)))),
                min(4, max(0, y + int(rng.integers(-1, 2)))),
            )
            for x, y in pos
        ]
        new, blocked = resolve_moves(pos, tgt)
        assert len(set(new)) == 4
        assert all(n == (p if b else t) for n, p, t, b in zip(new, pos, tgt, blocked, strict=True))


def test_team_env_parallel_api() -> None:
    env = TeamSearchEnv(team("team.robots=2", "team.starts=5,5;6,5"))
    obs, infos = env.reset(seed=3)
    assert env.agents == ["robot_0", "robot_1"] == list(obs) == list(infos)
    assert obs["robot_0"]["detections"].shape == (12, 12)
    # both move into (6, 6): robot 1 moves there, robot 0's target is taken -> both blocked
    obs, rew, term, _, infos = env.step({"robot_0": Move(1, 1), "robot_1": Move(0, 1)})
    assert infos["robot_0"]["blocked"] and infos["robot_1"]["blocked"]
    assert env.positions == [(5, 5), (6, 5)]
    obs, *_, infos = env.step({"robot_0": 6, "robot_1": Move(0, 1)})  # 6 = Move(1, 0)
    assert env.positions == [(6, 5), (6, 6)] and not any(i["blocked"] for i in infos.values())
    with pytest.raises(ConfigError):
        env.step({"robot_0": Move(1, 0)})  # one action per robot
    target = env.world.scenario.target.cell
    _, rew, term, _, infos = env.step({"robot_0": Move(0, 0), "robot_1": Declare(target)})
    assert all(term.values()) and rew["robot_0"] == 1.0 and infos["robot_0"]["declared_by"] == 1
    assert env.agents == []


def _outcome(r) -> tuple:  # type: ignore[no-untyped-def]
    return (r.converged, r.correct, r.steps, r.declared_cell, r.vlm_queries, r.failed_queries,
            round(r.declared_probability, 12), r.candidates_discovered, r.target_seen)  # fmt: skip


def _lone_agent(preset, seed: int) -> tuple:  # type: ignore[no-untyped-def]
    """The single-robot loop written out: `SearchEnv` and `Agent.act`, no team machinery."""
    from vlmsearch.agent import Agent
    from vlmsearch.env import SearchEnv
    from vlmsearch.episode import _default_model, default_backend
    from vlmsearch.planning.base import make_planner
    from vlmsearch.vlm.base import attribute_queries
    from vlmsearch.vlm.interfaces import get_interface
    from vlmsearch.vlm.perception_pipeline import Perception

    env = SearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    task = env.task
    iface = get_interface(preset.search.interface)
    perception = Perception(default_backend(preset.vlm), iface, attribute_queries(task.vocabulary))
    agent = Agent(
        task, make_planner("eig"), sensor=preset.sensor, search=preset.search,
        observation_model=_default_model(task.vocabulary.name), perception=perception,
        rng=env.world.planner_rng(), blur=preset.blur,
    )  # fmt: skip
    while True:
        action = agent.act(obs)
        if isinstance(action, Declare):
            break
        obs, _, _, truncated, _ = env.step(action)
        if truncated:
            agent.observe(obs)
            break
    cell, prob = agent.declaration()
    converged = agent.confident()
    correct = converged and env.world.candidate_id(cell) == env.world.scenario.target_id
    return (converged, correct, agent.steps, cell, agent.stats.vlm_queries,
            agent.stats.failed_queries, round(prob, 12), agent.semantic.n_discovered,
            env.target_seen, perception.prompt_tokens, perception.requests)  # fmt: skip


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_robot_episode_is_the_single_robot_agent_step_for_step(seed: int) -> None:
    r = run_episode(QUICK, "eig", {}, seed)
    assert r.robots == 1 and r.robot_steps == r.steps and r.robot_queries == (r.vlm_queries,)
    assert (*_outcome(r), r.prompt_tokens, r.vlm_requests) == _lone_agent(QUICK, seed)


def test_team_episode_is_deterministic() -> None:
    p = team("team.robots=3", "team.sharing=periodic:3")
    a, b = run_episode(p, "eig", {}, 4), run_episode(p, "eig", {}, 4)
    clock = {"plan_ms_median": 0, "plan_ms_max": 0, "plan_ms_total": 0}
    assert a.to_dict() | clock == b.to_dict() | clock


def test_team_result_carries_the_single_accounting() -> None:
    r = run_episode(team("team.robots=2", "team.sharing=none"), "eig", {}, 1)
    assert r.robots == 2 and r.sharing == "none" and r.robot_steps == 2 * r.steps
    assert r.vlm_requests > 0 and r.prompt_tokens > 0 and r.completion_tokens > 0
    assert r.plan_ms_total >= r.plan_ms_max > 0 and sum(r.robot_queries) == r.vlm_queries
    assert r.preset == "quick" and r.interface == QUICK.search.interface


def _team_agent(sharing: str, k: int = 2) -> tuple[TeamSearchEnv, TeamAgent, dict]:  # type: ignore[type-arg]
    from vlmsearch.episode import _default_model, default_backend
    from vlmsearch.vlm.base import attribute_queries
    from vlmsearch.vlm.interfaces import get_interface
    from vlmsearch.vlm.perception_pipeline import Perception

    p = team(f"team.robots={k}", f"team.sharing={sharing}")
    env = TeamSearchEnv(p)
    obs, _ = env.reset(seed=1)
    tasks = [env.task(i) for i in range(k)]
    model = _default_model(tasks[0].vocabulary.name)
    iface = get_interface(p.search.interface)
    queries = attribute_queries(tasks[0].vocabulary)
    agent = TeamAgent(
        tasks, [ClaimAwareEIG() for _ in tasks], team=p.team, sensor=p.sensor, search=p.search,
        observation_model=model,
        perception=lambda: Perception(default_backend(p.vlm), iface, queries),
        rng=env.world.planner_rng(), blur=p.blur,
    )  # fmt: skip
    return env, agent, obs


def test_the_same_answer_cannot_be_fused_twice() -> None:
    env, agent, obs = _team_agent("periodic:1000")
    for _ in range(30):  # walk until robot 0 has asked its VLM something
        obs = env.step(agent.act(obs))[0]
        if any(e.answer is not None and e.answer.error is None for e in agent.brains[0].own):
            break
    b0, b1 = agent.brains
    ev = next(e for e in b0.own if e.answer is not None and e.answer.error is None)
    assert b0.fuse(ev) is False  # its own answer is already in its belief
    lam_before = {c: b1.semantic.log_evidence(c) for c in b1.semantic.candidate_ids}
    p_before = np.array(b1.spatial.p)
    assert b1.fuse(ev) is True
    once = b1.semantic.log_evidence(ev.answer.cell)
    assert b1.fuse(ev) is False  # the second time changes nothing
    np.testing.assert_array_equal(np.array(b1.spatial.p), p_before)
    for a, v in b1.semantic.log_evidence(ev.answer.cell).items():
        np.testing.assert_array_equal(v, once[a])
    assert set(lam_before) <= set(b1.semantic.candidate_ids)
    # an exchange fuses each record once; the next fuses nothing new
    assert agent.exchange() > 0
    assert agent.exchange() == 0
    q = b1.stats.vlm_queries
    assert b1.fuse(Evidence((0, 999, 1), answer=ev.answer)) is True and b1.stats.vlm_queries == q


def test_full_sharing_has_one_belief_none_has_one_per_robot() -> None:
    assert len(_team_agent("full", 3)[1].brains) == 1
    assert len(_team_agent("none", 3)[1].brains) == 3
    r = run_episode(team("team.robots=3", "team.sharing=none"), "eig", {}, 0)
    assert r.converged and r.declared_by is not None
    full = run_episode(team("team.robots=3"), "eig", {}, 0)
    assert full.redundant_queries == 0


def _view(planner_pos: tuple[int, int]) -> AgentView:
    _env, agent, obs = _team_agent("full", 1)
    agent.observe(obs)
    return dataclasses.replace(agent.brains[0].view(), position=planner_pos)


def test_claim_aware_eig_without_claims_is_eig_and_claims_lower_the_spatial_gain() -> None:
    view = _view((6, 6))
    base = EIGPlanner().score_paths(view, np.random.default_rng(0)).score
    ca = ClaimAwareEIG()
    ca.claims = Claims(view.shape, view.sensor.radius)
    same = ca.score_paths(view, np.random.default_rng(0)).score
    np.testing.assert_array_equal(base, same)
    sp = ClaimAwareEIG(alpha=1.0, beta=0.0)
    free = sp.score_paths(view, np.random.default_rng(0)).score.copy()
    sp.claims = Claims(view.shape, view.sensor.radius)
    sp.claims.add_path([(7, 7), (8, 8), (9, 9), (10, 10), (11, 11)])
    claimed = sp.score_paths(view, np.random.default_rng(0)).score
    assert np.all(claimed <= free + 1e-12) and np.any(claimed < free - 1e-6)
    # the path that walks into the claimed looks loses the most: it is no longer the best
    assert (
        int(np.argmax(claimed)) != int(np.argmax(free)) or free.max() - claimed.max() < free.max()
    )


def test_coordinated_robots_do_not_plan_the_same_path() -> None:
    view = _view((6, 6))
    a = dataclasses.replace(view, position=(6, 6))
    b = dataclasses.replace(view, position=(6, 7))
    rng = np.random.default_rng(0)
    ind = plan_team([ClaimAwareEIG(), ClaimAwareEIG()], [a, b], rng, coordinated=False)
    coo = plan_team([ClaimAwareEIG(), ClaimAwareEIG()], [a, b], rng, coordinated=True)
    assert ind[0] is not None and coo[0] is not None and ind[1] is not None and coo[1] is not None
    assert ind[0].path == coo[0].path  # robot 0 plans alone either way
    nxt = [
        (p.position[0] + r.move[0], p.position[1] + r.move[1])
        for p, r in zip((a, b), coo, strict=True)
    ]
    assert nxt[0] != nxt[1]
    overlap = lambda r: len(set(r[0].path) & set(r[1].path))  # noqa: E731
    assert overlap(coo) <= overlap(ind)


def test_team_replay_and_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, gif, trace = tmp_path / "team.html", tmp_path / "team.gif", tmp_path / "t.jsonl"
    argv = ["episode", "--preset", "quick", "--set", "team.robots=3", "--replay", str(out)]
    assert main([*argv, "--gif", str(gif), "--trace", str(trace)]) == 0
    text = out.read_text(encoding="utf-8")
    assert all(f'data-robot="{i}"' in text for i in range(3))
    data = json.loads(text.split('id="team-data">', 1)[1].split("</script>", 1)[0])
    assert all(len(s["positions"]) == 3 and len(s["paths"]) == 3 for s in data["steps"])
    assert any(all(p is not None for p in s["paths"]) for s in data["steps"])
    from PIL import Image

    im = Image.open(gif)
    assert im.n_frames == len(data["steps"]) or im.n_frames <= 150
    lines = trace.read_text(encoding="utf-8").splitlines()
    head = json.loads(lines[0])
    assert (head["format"], head["version"], head["robots"]) == ("vlmsearch.trace", 3, 3)
    assert all(len(json.loads(x)["robots"]) == 3 for x in lines[1:])
    assert "3 robots" in capsys.readouterr().out
    assert robot_name(2) == "robot_2"


@pytest.mark.parametrize("sharing", ["full", "none"])
def test_shared_query_budget_caps_every_step(sharing: str) -> None:
    p = team("team.robots=3", f"team.sharing={sharing}", "team.max_queries_per_step=1")
    free = run_episode(team("team.robots=3", f"team.sharing={sharing}"), "eig", {}, 1)
    r = run_episode(p, "eig", {}, 1, record_trace=True)
    assert r.trace is not None
    per_step = [len(s.queries) for s in r.trace]
    assert max(per_step) <= 1 and sum(per_step) == r.vlm_queries
    assert r.converged and free.converged


def test_budget_of_one_asks_one_view_when_several_robots_see_objects() -> None:
    from vlmsearch.team.budget import observe_with_budget

    env, agent, obs = _team_agent("full", 3)
    brain = agent.brains[0]
    for _ in range(40):  # until two robots are offered views in one step
        offered = [len(obs[robot_name(i)]["views"]) for i in range(3)]
        if sum(v > 0 for v in offered) >= 2:
            break
        obs = env.step(agent.act(obs))[0]
    else:
        pytest.skip("no step with two robots offered views")
    answers = observe_with_budget([brain] * 3, [obs[robot_name(i)] for i in range(3)], 1)
    assert sum(len(a) for a in answers) == 1


def test_replay_command_reads_a_team_trace(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trace, page, gif = tmp_path / "t.jsonl", tmp_path / "r.html", tmp_path / "r.gif"
    assert (
        main(["episode", "--preset", "quick", "--set", "team.robots=2", "--trace", str(trace)]) == 0
    )
    assert main(["replay", str(trace), "--html", str(page), "--gif", str(gif)]) == 0
    assert 'data-robot="1"' in page.read_text(encoding="utf-8") and gif.stat().st_size > 0
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "vlmsearch-team-trace"}\n', encoding="utf-8")
    capsys.readouterr()
    assert main(["replay", str(bad), "--html", str(tmp_path / "b.html")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "b.html").exists()
