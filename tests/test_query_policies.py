"""Query policies in whole episodes: `every` unchanged, thresholds and caps obeyed, kept views,
the agent's gain and the planner's agree, bad specs rejected, `--set` on every command."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import vlmsearch.agent as agent_module
from vlmsearch.agent import Agent
from vlmsearch.belief.observation_model import default_observation_model
from vlmsearch.cli import main
from vlmsearch.config import Preset, get_preset
from vlmsearch.env import SearchEnv
from vlmsearch.episode import run_episode
from vlmsearch.errors import ConfigError
from vlmsearch.planning import make_planner
from vlmsearch.planning.query_policy import Selective
from vlmsearch.planning.semantic_state import SemanticState
from vlmsearch.vlm.base import attribute_queries
from vlmsearch.vlm.embedded.model import EmbeddedVLM
from vlmsearch.vlm.interfaces import get_interface
from vlmsearch.vlm.perception_pipeline import Perception
from vlmsearch.world.actions import Declare

QUICK = get_preset("quick")
PAPER = get_preset("paper")
TIMING = {"plan_ms", "plan_ms_median", "plan_ms_max", "plan_ms_total"}
BALANCED = {"alpha": 0.5, "beta": 0.5}


def _with(preset: Preset, spec: str, **search: Any) -> Preset:
    return dataclasses.replace(
        preset, search=dataclasses.replace(preset.search, query_policy=spec, **search)
    )


def _strip(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _agent(preset: Preset, seed: int) -> tuple[SearchEnv, Agent, dict[str, Any]]:
    env = SearchEnv(preset)
    obs, _ = env.reset(seed=seed)
    agent = Agent(
        env.task,
        make_planner("eig", **BALANCED),
        sensor=preset.sensor,
        search=preset.search,
        observation_model=default_observation_model(env.task.vocabulary, 0),
        perception=Perception(
            EmbeddedVLM(), get_interface("direct-score"), attribute_queries(env.task.vocabulary)
        ),
        rng=env.world.planner_rng(),
        blur=preset.blur,
    )
    return env, agent, obs


@pytest.mark.parametrize("spec", ["every", "selective:tau=0", "cost:bits_per_1k_tokens=0"])
@pytest.mark.parametrize("planner", ["eig", "coverage"])
def test_every_and_zero_thresholds_are_bit_identical(spec: str, planner: str) -> None:
    params = BALANCED if planner == "eig" else {}
    base = run_episode(QUICK, planner, params, 3, record_trace=True)
    got = run_episode(_with(QUICK, spec), planner, params, 3, record_trace=True)
    assert _strip(got.to_dict(include_trace=True)) == _strip(base.to_dict(include_trace=True))


def test_a_huge_threshold_queries_nothing() -> None:
    res = run_episode(_with(QUICK, "selective:tau=1e9"), "eig", BALANCED, 1)
    assert res.vlm_queries == 0 and res.candidates_discovered == 0


def test_discover_asks_once_about_each_new_object_under_a_huge_threshold() -> None:
    res = run_episode(_with(PAPER, "selective:tau=1e9:discover=true"), "eig", BALANCED, 1)
    assert res.candidates_discovered > 0
    assert res.vlm_queries == res.candidates_discovered + res.failed_queries


def test_a_huge_threshold_stops_the_queries_after_the_first_answers() -> None:
    env, agent, obs = _agent(QUICK, 2)
    while agent.stats.vlm_queries < 3:  # the first answers, under `every`
        action = agent.act(obs)
        assert not isinstance(action, Declare)
        obs, *_ = env.step(action)
    asked = agent.stats.vlm_queries
    agent.query_policy = Selective(1e9)
    for _ in range(60):
        action = agent.act(obs)
        if isinstance(action, Declare):
            break
        obs, *_ = env.step(action)
    assert agent.stats.vlm_queries == asked and agent.stats.skipped_views > 0


DENSE = PAPER.with_overrides(
    world={"n_candidates": 40},
    sensor={"radius": 2, "image_radius": 2, "p_detect": 1.0, "p_false_alarm": 0.0},
    search={"t_max": 60},
)


@pytest.mark.parametrize("k", [1, 2])
def test_budget_never_asks_more_than_k_per_step(k: int) -> None:
    res = run_episode(_with(DENSE, f"budget:k={k}"), "eig", BALANCED, 0, record_trace=True)
    every = run_episode(DENSE, "eig", BALANCED, 0, record_trace=True)
    assert res.trace is not None and every.trace is not None
    assert max(len(s.queries) for s in res.trace) <= k
    assert max(len(s.queries) for s in every.trace) > k  # the cap had something to cut
    assert res.vlm_queries > 0


def test_selective_asks_exactly_the_views_worth_tau(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[list[Any], np.ndarray, np.ndarray]] = []
    original = agent_module.Agent.choose_views

    def spy(self: Agent, looks: Any, policy: Any = None) -> list[bool]:
        chosen = original(self, looks, policy)
        if looks:
            seen.append((looks, self.look_gains(looks), np.array(chosen)))
        return chosen

    monkeypatch.setattr(agent_module.Agent, "choose_views", spy)
    res = run_episode(_with(PAPER, "selective:tau=0.03"), "eig", BALANCED, 1)
    assert res.vlm_queries == sum(int(c.sum()) for _, _, c in seen) > 0
    for looks, gains, asked in seen:
        assert np.all(gains[asked] >= 0.03)
        cells = [looks[i][0] for i in np.flatnonzero(asked)]
        assert len(set(cells)) == len(cells)  # one question per object and step
        for i in np.flatnonzero(~asked & (gains >= 0.03)):  # worth it, but a better look won
            assert looks[i][0] in cells
    assert any((~c).any() for _, _, c in seen)


def test_kept_views_are_asked_later_and_recorded() -> None:
    """A skipped view can be asked about at a later step; the trace records its camera log."""
    preset = _with(PAPER, "selective:tau=0.03")
    env, agent, obs = _agent(preset, 0)
    late = []
    for _ in range(preset.search.t_max):
        action = agent.act(obs)
        late += [q for q in agent.last_queries if q.position != agent.position]
        if isinstance(action, Declare):
            break
        obs, *_ = env.step(action)
    assert late, "no kept view was asked about later"
    for q in late:  # its viewpoint was used when it was imaged: the camera does not repeat it
        assert q.position in agent.queried_from[q.cell]
    res = run_episode(preset, "eig", BALANCED, 0, record_trace=True)
    assert res.trace is not None
    assert sum(len(s.queries) for s in res.trace) == res.vlm_queries


def test_the_agent_and_the_planner_estimate_the_same_next_look_gain() -> None:
    """The policy's gain (agent's own random numbers) is the planner's g_j(1), up to MC noise."""
    env, agent, obs = _agent(PAPER, 4)
    for _ in range(80):
        action = agent.act(obs)
        if isinstance(action, Declare):
            break
        obs, *_ = env.step(action)
    planner = agent.planner
    gain = planner._gain  # type: ignore[attr-defined]
    assert gain is not None and agent.semantic.n_discovered >= 2
    state = SemanticState.from_belief(agent.semantic, agent.queried_from)
    g_known, g_new = gain.gains_by_answers(state)
    cells = list(state.cells)
    empty = next((x, 0) for x in range(PAPER.world.width) if (x, 0) not in cells)
    for d, (i, j) in ((0, (1, 0)), (1, (0, 1))):  # near and far looks
        mine = agent.look_gains([(c, d) for c in cells] + [(empty, d)])
        want = np.append(g_known[:, i, j], g_new[i, j])
        np.testing.assert_allclose(mine, want, atol=0.01, rtol=0.1)


def test_bad_policy_specs_fail_when_the_agent_is_built() -> None:
    for spec in ("nope", "selective:tau=-1", "budget:k=0", "selective:tau=nan", "every:x=1"):
        with pytest.raises(ConfigError):
            run_episode(_with(QUICK, spec), "random", {}, 0)


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("bad", ["nope", "selective:tau=-1", "budget:k=0", "selective:y=2"])
def test_a_bad_set_policy_is_one_line_exit_2(
    bad: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["episode", "--preset", "quick", "--set", f"search.query_policy={bad}"]
    assert main(argv) == 2
    _one_error_line(capsys)
    out = tmp_path / "study"
    assert main(["search-study", "--preset", "quick", "--trials", "1", "--conditions", "random",
                 "--executor", "serial", "--no-progress", "--out", str(out),
                 "--set", f"search.query_policy={bad}"]) == 2  # fmt: skip
    _one_error_line(capsys)


def test_set_query_policy_in_episode_search_study_and_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sel = ["--set", "search.query_policy=selective:tau=0.03"]
    argv = ["episode", "--preset", "quick", "--seed", "1", "--json"]
    assert main(argv) == 0
    every = json.loads(capsys.readouterr().out)
    assert main([*argv, *sel]) == 0
    selective = json.loads(capsys.readouterr().out)
    assert selective["vlm_queries"] < every["vlm_queries"]
    out = tmp_path / "study"
    assert main(["search-study", "--preset", "quick", "--trials", "1", "--conditions",
                 "eig:alpha=0.5:beta=0.5", "--executor", "serial", "--no-progress",
                 "--out", str(out), *sel]) == 0  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    assert config["preset"]["search"]["query_policy"] == "selective:tau=0.03"
    sweep = tmp_path / "sweep"
    assert main(["sweep", "--preset", "quick", "--trials", "1", "--conditions", "random",
                 "--no-calibrate", "--executor", "serial", "--no-progress", "--out", str(sweep),
                 "--grid", "search.query_policy=every,budget:k=1", *sel]) == 0  # fmt: skip
    assert (sweep / "trials.csv").exists()


# -- decisive: the decision-aware value of a look (issue 30) ----------------------------------


def test_decisive_zero_threshold_is_every() -> None:
    base = run_episode(QUICK, "eig", BALANCED, 3, record_trace=True)
    got = run_episode(_with(QUICK, "decisive:tau=0"), "eig", BALANCED, 3, record_trace=True)
    assert _strip(got.to_dict(include_trace=True)) == _strip(base.to_dict(include_trace=True))


def test_decisive_asks_exactly_the_views_worth_tau(monkeypatch: pytest.MonkeyPatch) -> None:
    every = run_episode(PAPER, "eig", BALANCED, 1)
    seen: list[tuple[Any, np.ndarray, np.ndarray, np.ndarray]] = []
    original = agent_module.Agent.choose_views

    def spy(self: Agent, looks: Any, policy: Any = None) -> list[bool]:
        new = np.array([c not in self.semantic for c, _ in looks], dtype=bool)
        values = self.look_values(looks, self.policy_now()) if looks else np.zeros(0)
        chosen = original(self, looks, policy)
        if looks:
            seen.append((looks, values, np.array(chosen), new))
        return chosen

    monkeypatch.setattr(agent_module.Agent, "choose_views", spy)
    res = run_episode(_with(PAPER, "decisive:tau=0.005"), "eig", BALANCED, 1)
    assert res.vlm_queries == sum(int(c.sum()) for _, _, c, _ in seen) > 0
    for _, values, asked, new in seen:
        assert np.all((values[asked] >= 0.005) | new[asked])  # worth it, or a first look
    assert any((~c).any() for _, _, c, _ in seen)  # something was declined
    assert res.vlm_queries < every.vlm_queries


def test_decision_values_are_the_expected_rise_of_max_pi() -> None:
    """One known candidate and one undiscovered (N = 2): max π = o / (o + 1), and the value
    of k answers is E[o'/(o'+1)] − o/(o+1) over the model's odds histogram, exactly."""
    env, agent, obs = _agent(PAPER, 4)
    for _ in range(80):
        action = agent.act(obs)
        if isinstance(action, Declare) or agent.semantic.n_discovered >= 3:
            break
        obs, *_ = env.step(action)
    gain = agent._look_gain_model()
    state = SemanticState.from_belief(agent.semantic, agent.queried_from)
    assert state.n_discovered >= 2
    v_known, v_new = gain.decision_by_answers(state)
    g_known, g_new = gain.gains_by_answers(state)
    assert v_known.shape == g_known.shape and v_known[:, 0, 0].tolist() == [0.0] * len(v_known)
    assert v_new.shape == g_new.shape and v_new[0, 0] == 0.0
    _, pi, _ = agent.semantic.posterior()
    leader = int(np.argmax(pi))
    low = int(np.argmin(pi))
    # the leader's own answers can move max π most; a candidate far behind moves it little
    assert v_known[leader, 1, 0] > 0 and v_known[leader, 1, 0] >= v_known[low, 1, 0] - 1e-12
    one = dataclasses.replace(
        state,
        cells=state.cells[:1],
        log_evidence=tuple(a[:1] for a in state.log_evidence),
        queried_from=state.queried_from[:1],
        n_total=2,
    )
    v1, _ = gain.decision_by_answers(one)
    hist = gain.known_histograms(one.log_evidence)
    o = float(one.odds()[0])
    ref = (hist.weight[0] * (hist.odds[0] / (hist.odds[0] + 1.0))).sum(axis=1) - o / (o + 1.0)
    ref[0] = 0.0
    want = ref[gain._grid] if gain._grid is not None else ref  # type: ignore[attr-defined]
    np.testing.assert_allclose(v1[0], want, rtol=0, atol=1e-15)


def test_decisive_spec_and_bad_values() -> None:
    from vlmsearch.planning.query_policy import Decisive, make_query_policy

    p = make_query_policy("decisive:tau=0.01")
    assert isinstance(p, Decisive) and p.tau == 0.01 and p.discover and p.keeps_skipped
    assert p.spec == "decisive:tau=0.01"
    assert make_query_policy("decisive:tau=0.01:discover=false").spec.endswith("discover=false")
    for bad in ("decisive:tau=-1", "decisive:tau=nan", "decisive:discover=2"):
        with pytest.raises(ConfigError):
            make_query_policy(bad)
    sel = p.select(np.array([0.02, 0.001, 0.0]), np.array([False, False, True]))
    assert sel.tolist() == [True, False, True]


def test_best_per_answer_is_the_first_look_at_one_answer_and_a_run_beyond() -> None:
    from vlmsearch.planning.query_policy import best_per_answer, first_look

    v1 = np.array([[0.0, 0.2]])  # k_max = 1, no distance model
    assert best_per_answer(v1, False).tolist() == first_look(v1, False).tolist()
    split = np.array([[[0.0, 0.01], [0.3, 0.0]]])  # (k_n, k_f) with k_max = 1
    assert best_per_answer(split, True).tolist() == first_look(split, True).tolist()
    run = np.array([[[0.0, 0.001, 0.03, 0.04], [0.1, 0.2, 0.21, 0.22]]])  # k_max = 3
    near, far = best_per_answer(run, True)[0]
    assert np.isclose(far, 0.03 / 2) and np.isclose(near, 0.1)  # two far answers pay off


def test_decisive_lookahead_builds_a_longer_look_model() -> None:
    env, agent, obs = _agent(_with(PAPER, "decisive:tau=0.002:lookahead=4"), 0)
    for _ in range(30):
        action = agent.act(obs)
        if isinstance(action, Declare):
            break
        obs, *_ = env.step(action)
    gain = agent._look_gain_model()
    assert gain.k_max == 4
    from vlmsearch.planning.query_policy import make_query_policy

    for bad in ("decisive:lookahead=0", "decisive:lookahead=9", "decisive:lookahead=1.5"):
        with pytest.raises(ConfigError, match="lookahead"):
            make_query_policy(bad)
