"""mneme.envs: the polarity wrappers, in the Gymnasium conventions."""

import gymnasium as gym
import numpy as np
import pytest

from mneme.envs import ActuatorPolarity, PolaritySchedule


class Echo(gym.Env):
    """Returns the applied action as its observation."""

    observation_space = gym.spaces.Box(-1, 1, (2,), np.float64)
    action_space = gym.spaces.Box(-1, 1, (2,), np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2), {"seeded": seed}

    def step(self, action):
        return np.asarray(action, dtype=np.float64), 0.0, False, False, {}


def test_actuator_polarity_flips_the_chosen_actuators():
    env = ActuatorPolarity(Echo(), [1, -1])
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([0.3, 0.4]))
    np.testing.assert_array_equal(obs, [0.3, -0.4])
    env.signs = [-1, -1]
    np.testing.assert_array_equal(env.step([0.3, 0.4])[0], [-0.3, -0.4])
    np.testing.assert_array_equal(env.signs, [-1, -1])


def test_actuator_polarity_rejects_bad_signs():
    with pytest.raises(ValueError, match="expected shape"):
        ActuatorPolarity(Echo(), [1, -1, 1])
    with pytest.raises(ValueError, match=r"\+1 or -1"):
        ActuatorPolarity(Echo(), [1, 0.5])


def test_schedule_switches_between_episodes_and_reports_the_regime():
    env = PolaritySchedule(Echo(), {"a": [1, 1], "b": [-1, 1]}, ["a", "b", "a"])
    seen = []
    for k in range(3):
        obs, info = env.reset(seed=5 if k == 0 else None)
        assert info["regime"] == env.regime and env.episode == k
        obs, _, _, _, info = env.step([0.5, 0.5])
        seen.append((info["regime"], obs[0]))
    assert seen == [("a", 0.5), ("b", -0.5), ("a", 0.5)]
    with pytest.raises(RuntimeError, match="3 episodes are over"):
        env.reset()


def test_schedule_errors():
    with pytest.raises(ValueError, match="unknown regimes"):
        PolaritySchedule(Echo(), {"a": [1, 1]}, ["a", "c"])
    with pytest.raises(ValueError, match="at least one episode"):
        PolaritySchedule(Echo(), {"a": [1, 1]}, [])
    with pytest.raises(RuntimeError, match="call reset first"):
        PolaritySchedule(Echo(), {"a": [1, 1]}, ["a"]).regime


def test_reacher_wrapped_keeps_the_gymnasium_api():
    env = PolaritySchedule(gym.make("Reacher-v5"), {"none": [1, 1], "both": [-1, -1]},
                           ["none", "both"])
    obs, info = env.reset(seed=0)
    assert obs.shape == (10,) and info["regime"] == "none"
    out = env.step(env.action_space.sample())
    assert len(out) == 5 and out[4]["regime"] == "none"
