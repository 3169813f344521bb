"""mneme.Agent and mneme.GoalCost: the loop, the costs, the memory, and their errors."""

import numpy as np
import pytest

import mneme
from conftest import CHEAP, PointMass, drive


def make(cost=None, **kw):
    cost = cost if cost is not None else mneme.GoalCost([0], goal=[0.0], action_weight=0.01)
    return mneme.Agent(2, 1, [-1.0], [1.0], cost, config=kw.pop("config", CHEAP), seed=kw.pop("seed", 0), **kw)


def test_explores_then_plans_within_bounds():
    agent = make()
    assert agent.selected_block is None and len(agent.memory) == 0
    first = drive(agent, PointMass())
    assert first["action"] == "inserted" and first["block"] == 0
    assert first["reason"] == "the memory was empty"
    env = PointMass()
    obs = env.reset(0.5)
    u = agent.act(obs)
    assert u.shape == (1,) and u.dtype == np.float64 and -1.0 <= u[0] <= 1.0
    assert agent.selected_block == 0
    nxt = env.step(u)
    agent.observe(obs, u, nxt)
    assert agent.transitions == 1
    assert agent.scores[0] is not None and np.isfinite(agent.scores[0])
    obs = nxt
    for _ in range(19):
        u = agent.act(obs)
        nxt = env.step(u)
        agent.observe(obs, u, nxt)
        obs = nxt
    second = agent.end_episode()
    assert second["action"] in ("merged", "inserted")
    assert len(second["tests"]) == 1 and second["tests"][0]["block"] == 0
    assert second["faults"] == []
    assert agent.episode == 2


def test_same_seed_same_actions():
    runs = []
    for _ in range(2):
        agent = make(seed=7)
        drive(agent, PointMass())
        env = PointMass()
        runs.append(agent.act(env.reset(0.3)))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_config_dict_path_and_defaults(tmp_path):
    assert mneme.default_config()["mpc"]["planner"]["icem"]["population_size"] == 100
    agent = make(config={"memory": {"window": 4}})
    assert agent.config["memory"]["window"] == 4
    path = tmp_path / "agent.toml"
    path.write_text("seed = 3\n[memory]\nwindow = 5\n")
    agent = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0]), config=str(path))
    assert agent.config["memory"]["window"] == 5 and agent.config["seed"] == 3


def test_bad_config_is_an_error_naming_the_key(tmp_path):
    with pytest.raises(mneme.MnemeError, match="unknown field `windw`"):
        make(config={"memory": {"windw": 4}})
    with pytest.raises(OSError, match="missing.toml"):
        make(config=str(tmp_path / "missing.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("sed = 3\n")
    with pytest.raises(mneme.MnemeError, match="bad.toml:1"):
        make(config=str(bad))
    with pytest.raises(mneme.MnemeError, match="expected a dict"):
        make(config=3)


def test_wrong_shapes_and_values_are_errors():
    with pytest.raises(mneme.MnemeError, match="action_low: expected 1 values, got 2"):
        mneme.Agent(2, 1, [-1.0, -1.0], [1.0], mneme.GoalCost([0]))
    with pytest.raises(mneme.MnemeError, match="index 5 is outside"):
        mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([5]))
    with pytest.raises(mneme.MnemeError, match="cost must be"):
        mneme.Agent(2, 1, [-1.0], [1.0], "not a cost")
    agent = make()
    with pytest.raises(mneme.MnemeError, match="observation: expected 2 values, got 3"):
        agent.act([0.0, 0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match="non-finite"):
        agent.act([np.nan, 0.0])
    with pytest.raises(mneme.MnemeError, match="observed action"):
        agent.observe([0.0, 0.0], [0.0, 1.0], [0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match="no transition observed"):
        make().end_episode()


def test_goal_cost_forms_and_errors():
    assert mneme.GoalCost([1, 0], goal_indices=[2, 3]).indices == [1, 0]
    with pytest.raises(mneme.MnemeError, match="not both"):
        mneme.GoalCost([0], goal=[0.0], goal_indices=[1])
    with pytest.raises(mneme.MnemeError, match="goal has 2 values for 1 indices"):
        mneme.GoalCost([0], goal=[0.0, 1.0])
    with pytest.raises(mneme.MnemeError, match="given twice"):
        mneme.GoalCost([0, 0])
    with pytest.raises(mneme.MnemeError, match="action weight"):
        mneme.GoalCost([0], action_weight=-1.0)
    # The goal read from the observation: x towards obs[1] (here 2-D obs of which [1] is v).
    agent = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0], goal_indices=[1]), config=CHEAP)
    drive(agent, PointMass())
    assert agent.act([0.0, 0.5]).shape == (1,)
    assert agent.act([0.0, 0.5], goal=[0.2]).shape == (1,)
    with pytest.raises(mneme.MnemeError, match="agent goal"):
        agent.act([0.0, 0.5], goal=[0.2, 0.3])


def test_callable_cost_sees_the_whole_population_once_per_predicted_step():
    calls = []

    def cost(states, actions):
        calls.append((states.shape, actions.shape, states.dtype))
        return states[:, 0] ** 2 + 0.01 * actions[:, 0] ** 2

    agent = make(cost)
    drive(agent, PointMass())
    calls.clear()
    agent.act([0.5, 0.0])
    icem = CHEAP["mpc"]["planner"]["icem"]
    particles = CHEAP["mpc"]["rollout"]["num_particles"]
    assert len(calls) == icem["horizon"] * icem["num_iterations"]
    for s, u, dtype in calls:
        assert s[1] == 2 and u[1] == 1 and s[0] == u[0] and dtype == np.float32
        assert s[0] % particles == 0 and s[0] // particles <= icem["population_size"]


def test_callable_cost_errors_become_exceptions():
    def raises(states, actions):
        raise KeyError("from the cost")

    agent = make(raises)
    drive(agent, PointMass())  # exploring: the cost is not called
    with pytest.raises(KeyError, match="from the cost"):
        agent.act([0.5, 0.0])
    agent = make(lambda s, u: np.zeros(3))
    drive(agent, PointMass())
    with pytest.raises(mneme.MnemeError, match="returned 3 costs"):
        agent.act([0.5, 0.0])
    with pytest.raises(mneme.MnemeError, match="1-D array"):
        agent = make(lambda s, u: np.zeros((len(s), 2)))
        drive(agent, PointMass())
        agent.act([0.5, 0.0])
    # NaN costs rank last, as a diverged rollout's do with the built-in costs.
    agent = make(lambda s, u: np.where(u[:, 0] > 0, np.nan, s[:, 0] ** 2))
    drive(agent, PointMass())
    u = agent.act([0.5, 0.0])
    assert np.all(np.isfinite(u)) and -1.0 <= u[0] <= 1.0


def test_memory_save_load_and_continue(tmp_path):
    agent = make()
    drive(agent, PointMass())
    drive(agent, PointMass(sign=-1.0))
    blocks = agent.memory.blocks
    assert [b["episodes"][0] for b in blocks][0] == 0
    assert sum(len(b["episodes"]) for b in blocks) == 2
    assert sum(b["transitions"] for b in blocks) == 40
    agent.save(tmp_path / "mem")
    loaded = mneme.Memory.load(tmp_path / "mem")
    assert loaded.blocks == blocks and len(loaded) == len(blocks)
    again = make(memory=loaded)
    assert again.episode == 2 and len(again.memory) == len(blocks)
    assert make(memory=str(tmp_path / "mem")).episode == 2
    with pytest.raises(OSError):
        mneme.Memory.load(tmp_path / "nowhere")
    with pytest.raises(mneme.MnemeError, match="mneme.Memory or a folder path"):
        make(memory=3)
