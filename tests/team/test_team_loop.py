"""The one episode loop for K robots: its policies, counts unknown or assumed in a team,
the versioned team trace (and older unversioned ones), and the PettingZoo environment."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vlmsearch.belief.count import undiscovered_mass
from vlmsearch.cli import main
from vlmsearch.config import apply_overrides, get_preset
from vlmsearch.env.team import TeamSearchEnv, robot_name
from vlmsearch.episode import run_episode, write_trace
from vlmsearch.records import read_trace
from vlmsearch.team import Brain, Evidence, NoSharing, TeamAgent
from vlmsearch.vlm.perception_pipeline import SemanticObservation

QUICK = get_preset("quick")


def team(*sets: str):  # type: ignore[no-untyped-def]
    return apply_overrides(QUICK, list(sets))


def _team_agent(p, seed: int = 1, **policies):  # type: ignore[no-untyped-def]
    from vlmsearch.episode import _default_model, default_backend
    from vlmsearch.planning.base import make_planner
    from vlmsearch.vlm.base import attribute_queries
    from vlmsearch.vlm.interfaces import get_interface
    from vlmsearch.vlm.perception_pipeline import Perception

    env = TeamSearchEnv(p)
    obs, _ = env.reset(seed=seed)
    tasks = [env.task(i) for i in range(env.n_robots)]
    iface = get_interface(p.search.interface)
    queries = attribute_queries(tasks[0].vocabulary)
    agent = TeamAgent(
        tasks, [make_planner("eig") for _ in tasks], team=p.team, sensor=p.sensor,
        search=p.search, observation_model=_default_model(tasks[0].vocabulary.name),
        perception=lambda: Perception(default_backend(p.vlm), iface, queries),
        rng=env.world.planner_rng(), blur=p.blur, **policies,
    )  # fmt: skip
    return env, agent, obs


# -- counts the agent is not told, in a team ---------------------------------------------------


def _count_is_current(b: Brain) -> bool:
    """The undiscovered block of `b`'s belief is the one its evidence implies now."""
    assert b.count_prior is not None
    p = np.array(b.spatial.p, dtype=np.float64)
    for c in b.semantic.candidate_ids:
        p[c[0], c[1]] = 0.0
    want = undiscovered_mass(b.count_prior, p, b.semantic.n_discovered, b._rho0, p.size)
    got = b.semantic.undiscovered
    assert got is not None
    fields = ("m", "c", "m_next", "c_next")
    return bool(np.allclose([getattr(got, f) for f in fields], [getattr(want, f) for f in fields]))


def test_shared_evidence_moves_the_count_belief_under_unknown() -> None:
    """After an exchange each belief's count block follows the fused looks (it was stale)."""
    p = team("team.robots=2", "team.sharing=periodic:2", "search.candidate_count=unknown")
    env, agent, obs = _team_agent(p)
    exchanged = 0
    for _ in range(12):
        actions = agent.act(obs)
        if agent.steps >= 2 and (agent.steps - 1) % 2 == 0:
            exchanged += 1
        assert all(_count_is_current(b) for b in agent.brains), f"stale at step {agent.steps}"
        if any(type(a).__name__ == "Declare" for a in actions.values()):
            break
        obs, *_ = env.step(actions)
    assert exchanged > 0


def test_fuse_follows_the_count_model_not_the_true_count() -> None:
    """Under ``assumed:K`` a shared answer about a new candidate joins past K (the belief
    grows, as with the brain's own answers), whatever the task's true N."""
    from dataclasses import replace

    p = team("team.robots=2", "team.sharing=periodic:3", "search.candidate_count=assumed:1")
    _env, agent, _ = _team_agent(p)
    brain = agent.brains[1]
    brain.task = replace(brain.task, n_total=1)  # the truth says one; the count model grows
    d = {f.name: np.full(len(f.values), 1.0 / len(f.values)) for f in brain.task.vocabulary}
    for n, cell in enumerate([(1, 1), (3, 3)]):
        ans = SemanticObservation(cell, (0, 0), d, 1.0, None, "")
        assert brain.fuse(Evidence((0, 0, n + 1), answer=ans))
    assert brain.semantic.n_discovered == 2 and brain.stats.vlm_queries == 0


@pytest.mark.parametrize("count", ["unknown", "assumed:3"])
def test_a_team_runs_under_a_count_it_is_not_told(count: str) -> None:
    sets = ["team.robots=2", "team.sharing=periodic:3", f"search.candidate_count={count}"]
    r = run_episode(team(*sets), "eig", {}, 2)
    assert r.robots == 2 and r.steps > 0 and r.vlm_queries > 0
    assert r.candidates_discovered <= QUICK.world.n_candidates


# -- policies -----------------------------------------------------------------------------------


def test_the_sharing_policy_is_an_object_the_loop_calls() -> None:
    _env, agent, _ = _team_agent(team("team.robots=3"), sharing=NoSharing())
    assert len(agent.brains) == 3  # the preset says full; the policy given decides


# -- one versioned trace format -----------------------------------------------------------------


def test_team_trace_is_the_versioned_format_and_round_trips(tmp_path: Path) -> None:
    r = run_episode(team("team.robots=2"), "eig", {}, 1, record_trace=True)
    path = write_trace(r, tmp_path / "t.jsonl")
    tr = read_trace(path)
    assert tr.header.version == 3 and tr.header.robots == 2 and tr.header.team is not None
    assert tr.steps == r.trace and all(s.robots is not None for s in tr.steps)
    assert {q.robot for s in tr.steps for q in s.queries} <= {0, 1}
    assert sum(len(s.queries) for s in tr.steps) == r.vlm_queries
    one = run_episode(QUICK, "eig", {}, 1, record_trace=True)
    head = json.loads(write_trace(one, tmp_path / "one.jsonl").read_text().splitlines()[0])
    assert head["version"] == 2 and "robots" not in head  # a lone robot: version 2's layout


LEGACY_TEAM_TRACE = Path(__file__).parents[1] / "fixtures/legacy/team_trace_unversioned.jsonl"


def test_an_older_unversioned_team_trace_still_replays(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A trace the former team loop wrote (fixture, tests/fixtures/legacy/README.md)."""
    path = tmp_path / "old.jsonl"
    path.write_text(LEGACY_TEAM_TRACE.read_text(encoding="utf-8"), encoding="utf-8")
    head = json.loads(path.read_text().splitlines()[0])
    assert head["format"] == "vlmsearch-team-trace" and "version" not in head
    page = tmp_path / "old.html"
    assert main(["replay", str(path), "--html", str(page)]) == 0
    assert 'data-robot="1"' in page.read_text(encoding="utf-8")
    bad = tmp_path / "bad.jsonl"
    bad.write_text(path.read_text().replace('"positions"', '"where"', 1), encoding="utf-8")
    capsys.readouterr()
    assert main(["replay", str(bad), "--html", str(tmp_path / "b.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlmsearch: error:") and "line 2" in err[0]


def test_the_team_viewer_layout_is_the_legacy_one() -> None:
    """`records.team_view` of a versioned team trace has the former layout's fields, so
    the viewer draws both alike."""
    from vlmsearch.episode import episode_trace
    from vlmsearch.records.team_view import team_view

    lines = [json.loads(x) for x in LEGACY_TEAM_TRACE.read_text().splitlines()]
    r = run_episode(team("team.robots=2"), "eig", {}, 1, record_trace=True)
    header, steps = team_view(episode_trace(r))
    assert set(header) == set(lines[0])
    assert set(steps[0]) == set(lines[1]) and len(steps) == len(lines) - 1
    assert steps[0]["positions"] == lines[1]["positions"]


# -- PettingZoo ---------------------------------------------------------------------------------


def test_team_env_passes_pettingzoos_parallel_api_test() -> None:
    pytest.importorskip("pettingzoo", reason="the optional extra `multi` is not installed")
    from pettingzoo import ParallelEnv
    from pettingzoo.test import parallel_api_test

    env = TeamSearchEnv(team("team.robots=3"))
    assert isinstance(env, ParallelEnv) and env.unwrapped is env
    parallel_api_test(env, num_cycles=60)
    obs, _ = env.reset(seed=5, options={"anything": 1})
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert env.action_space(a) is env.action_space(robot_name(0))
    moves = {a: 0 for a in env.agents}  # no declaration: the team walks until T_max
    for _ in range(3):
        obs, *_ = env.step(moves)
    assert all(env.observation_space(a).contains(obs[a]) for a in env.agents)


def test_the_query_budget_writes_no_agent_internals() -> None:
    """The shared budget calls the agent's public methods (`sense`, `choose_views`,
    `look_gains`, `perceive`, `skip_view`, `forget_kept_views`) and assigns none of its
    attributes (it once copied `Agent.observe` and set positions and kept views)."""
    import ast

    import vlmsearch.team.budget as budget

    tree = ast.parse(Path(budget.__file__).read_text(encoding="utf-8"))
    writes = [
        ast.unparse(t)
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign | ast.AugAssign | ast.AnnAssign)
        for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
        if isinstance(t, ast.Attribute)
        and not (isinstance(t.value, ast.Name) and t.value.id == "self")
    ]
    assert writes == []


def test_a_lone_robot_keeps_the_per_step_query_budget() -> None:
    """The budget is a policy of the one loop, so it caps a team of one too (the former
    single-robot loop ignored ``team.max_queries_per_step``)."""
    free = run_episode(QUICK, "eig", {}, 6, record_trace=True)
    capped = run_episode(team("team.max_queries_per_step=1"), "eig", {}, 6, record_trace=True)
    assert free.trace is not None and capped.trace is not None
    assert max(len(s.queries) for s in free.trace) > 1
    assert max(len(s.queries) for s in capped.trace) <= 1


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (lambda recs: recs[1]["robots"][0].update(position=["a", "b"]), "robot position"),
        (lambda recs: recs[1]["robots"].pop(), "one robot record per robot"),
        (lambda recs: recs[0].update(robots=0), "robots"),
        (lambda recs: recs[1]["queries"].append({"cell": [0, 0], "robot": "x"}), "query robot"),
    ],
)
def test_a_bad_versioned_team_trace_is_one_line(
    edit, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:  # type: ignore[no-untyped-def]
    r = run_episode(team("team.robots=2"), "eig", {}, 1, record_trace=True)
    path = write_trace(r, tmp_path / "t.jsonl")
    recs = [json.loads(x) for x in path.read_text().splitlines()]
    edit(recs)
    path.write_text("".join(json.dumps(x) + "\n" for x in recs), encoding="utf-8")
    capsys.readouterr()
    assert main(["replay", str(path), "--html", str(tmp_path / "t.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "t.html").exists()
