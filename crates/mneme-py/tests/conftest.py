"""Shared fixtures: a cheap agent config and a 1-D point mass to drive it."""

import numpy as np

#: Small planner and short training: the tests check behaviour, not control quality.
CHEAP = {
    "exploration": {"steps": 20},
    "mpc": {
        "planner": {"icem": {"population_size": 16, "num_elites": 4, "horizon": 6,
                             "num_iterations": 2}},
        "rollout": {"num_particles": 2},
    },
    "memory": {"model": {"train": {"max_epochs": 15}}},
}


class PointMass:
    """x' = x + 0.1 v, v' = v + 0.1 sign * u: observation (x, v), action u in [-1, 1]."""

    def __init__(self, sign: float = 1.0):
        self.sign = sign
        self.s = np.zeros(2)

    def reset(self, x0: float = 0.0) -> np.ndarray:
        self.s = np.array([x0, 0.0])
        return self.s.copy()

    def step(self, u) -> np.ndarray:
        x, v = self.s
        self.s = np.array([x + 0.1 * v, v + 0.1 * self.sign * float(np.asarray(u)[0])])
        return self.s.copy()


def drive(agent, env: PointMass, steps: int = 20, x0: float = 0.5) -> dict:
    """One episode of `steps` steps; returns the memory's decision."""
    obs = env.reset(x0)
    for _ in range(steps):
        u = agent.act(obs)
        nxt = env.step(u)
        agent.observe(obs, u, nxt)
        obs = nxt
    return agent.end_episode()

