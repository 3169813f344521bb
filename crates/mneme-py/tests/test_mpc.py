"""mneme.Mpc: the planner over dynamics given as a callable, and its errors."""

import numpy as np
import pytest

import mneme
from conftest import CHEAP


def point_mass(states, actions):
    """The conftest point mass, batched: x' = x + 0.1 v, v' = v + 0.1 u."""
    x, v = states[:, 0], states[:, 1]
    return np.stack([x + 0.1 * v, v + 0.1 * actions[:, 0]], axis=1)


def make(dynamics=point_mass, cost=None, **kw):
    cost = cost if cost is not None else mneme.GoalCost([0], goal=[0.0], action_weight=0.01)
    return mneme.Mpc(2, 1, [-1.0], [1.0], cost, dynamics,
                     config=kw.pop("config", CHEAP), seed=kw.pop("seed", 0))


def test_mpc_over_the_true_dynamics_reaches_the_goal():
    calls = []

    def dynamics(states, actions):
        calls.append((states.shape, actions.shape, states.dtype))
        return point_mass(states, actions)

    mpc = make(dynamics)
    s = np.array([0.5, 0.0])
    for _ in range(60):
        u = mpc.act(s)
        assert u.shape == (1,) and -1.0 <= u[0] <= 1.0
        s = point_mass(s[None], u[None])[0]
    assert abs(s[0]) < 0.05, s
    # Once per planned step, for the whole population (16 sequences x 2 particles).
    assert calls[0] == ((32, 2), (32, 1), np.float32)
    assert len(calls) == 60 * 2 * 6  # steps x iterations x horizon


def test_same_seed_same_actions_and_reset_forgets_the_warm_start():
    s = np.array([0.4, 0.1])
    warm, same, cold = make(seed=3), make(seed=3), make(seed=3)
    first = [m.act(s) for m in (warm, same, cold)]
    np.testing.assert_array_equal(first[0], first[1])
    np.testing.assert_array_equal(first[0], first[2])
    cold.reset()
    second = [m.act(s) for m in (warm, same, cold)]
    np.testing.assert_array_equal(second[0], second[1])
    # The same random stream without the warm start: a different plan.
    assert not np.array_equal(second[0], second[2])


def test_callable_cost_and_goal_override():
    mpc = make(cost=lambda s, u: (s[:, 0] - 0.3) ** 2)
    assert mpc.act([0.0, 0.0]).shape == (1,)
    goal = make(cost=mneme.GoalCost([0], goal_indices=[1]))
    assert goal.act([0.0, 0.5], goal=[0.2]).shape == (1,)


def test_errors_name_what_was_wrong():
    with pytest.raises(mneme.MnemeError, match="dynamics must be a callable"):
        make(dynamics="not callable")
    with pytest.raises(mneme.MnemeError, match="mpc: cost must be"):
        make(cost=3)
    with pytest.raises(mneme.MnemeError, match="action_low: expected 1 values"):
        mneme.Mpc(2, 1, [-1.0, 0.0], [1.0], mneme.GoalCost([0]), point_mass)
    with pytest.raises(mneme.MnemeError, match="unknown field"):
        make(config={"mpc": {"horizn": 3}})
    mpc = make()
    with pytest.raises(mneme.MnemeError, match="state: expected 2 values, got 3"):
        mpc.act([0.0, 0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match="non-finite"):
        mpc.act([np.nan, 0.0])

    def raises(states, actions):
        raise RuntimeError("simulator down")

    with pytest.raises(RuntimeError, match="simulator down"):
        make(raises).act([0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match=r"returned shape \[32, 1\] for \(32, 2\)"):
        make(lambda s, u: s[:, :1]).act([0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match="2-D array"):
        make(lambda s, u: "no").act([0.0, 0.0])
    with pytest.raises(mneme.MnemeError, match="goal"):
        mpc.act([0.0, 0.0], goal=[0.1, 0.2])

    # Both callables fail in one plan (the cost on the first step, the dynamics on the
    # second): an error is raised and none is left over for the next call.
    failing = {"now": True, "calls": 0}

    def flaky_dynamics(states, actions):
        failing["calls"] += 1
        if failing["now"] and failing["calls"] > 1:
            raise RuntimeError("dynamics down")
        return point_mass(states, actions)

    def flaky_cost(states, actions):
        if failing["now"]:
            raise KeyError("cost down")
        return states[:, 0] ** 2

    both = make(flaky_dynamics, cost=flaky_cost)
    with pytest.raises((RuntimeError, KeyError)):
        both.act([0.0, 0.0])
    failing["now"] = False
    assert both.act([0.0, 0.0]).shape == (1,)
    # After an error the controller still plans.
    assert mpc.act([0.0, 0.0]).shape == (1,)


def test_non_finite_next_states_rank_last():
    # Pushing harder than 0.5 towards the goal "diverges": the plan avoids it, where the
    # unconstrained plan pushes harder.
    def diverging(states, actions):
        nxt = point_mass(states, actions)
        nxt[actions[:, 0] < -0.5] = np.nan
        return nxt

    assert make().act([0.5, 0.0])[0] < -0.5
    u = make(diverging).act([0.5, 0.0])
    assert -0.5 <= u[0] < 0.0
