"""Time per control step from Python at Reacher-v5's sizes (observation 10, action 2; mneme's
default planner: population 100, 3 iterations, horizon 30, 5 particles).

The same agent is timed from Python (the wall time of ``Agent.act``) and inside the Rust
library (``Agent.last_act_seconds``: the plan alone), so the ratio is the binding's overhead;
then with the cost as a Python callable computing the same cost over the whole population,
against the built-in ``GoalCost`` at the same rollout chunking (one chunk).

    python -m mneme.bench.step [--steps 200] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np

import mneme
from mneme.bench.reacher import COST


def _agent(cost, seed: int, config: dict | None = None) -> tuple[mneme.Agent, gym.Env]:
    env = gym.make("Reacher-v5")
    space = env.action_space
    agent = mneme.Agent(10, 2, space.low, space.high, cost, config=config, seed=seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(50):  # one exploration episode, so that every later act plans
        u = agent.act(obs)
        nxt, *_ = env.step(u)
        agent.observe(obs, u, nxt)
        obs = nxt
    agent.end_episode()
    return agent, env


def _time(agent: mneme.Agent, env: gym.Env, steps: int, seed: int) -> tuple[list, list]:
    wall, inner = [], []
    obs, _ = env.reset(seed=seed + 1)
    for t in range(steps):
        clock = time.perf_counter()
        u = agent.act(obs)
        wall.append(time.perf_counter() - clock)
        inner.append(agent.last_act_seconds)
        nxt, _, term, trunc, _ = env.step(u)
        agent.observe(obs, u, nxt)
        obs = nxt
        if term or trunc:
            agent.end_episode()
            obs, _ = env.reset()
    return wall, inner


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mneme.bench.step", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200, help="timed control steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    goal = mneme.GoalCost(**COST)
    w = np.float32(COST["action_weight"])

    def callable_cost(states, actions):
        return (states[:, 8:10] ** 2).sum(1) + w * (actions ** 2).sum(1)

    one_chunk = {"mpc": {"rollout": {"num_chunks": 1}}}
    results = {}
    for name, cost, config in [("goal_cost", goal, None),
                               ("goal_cost_one_chunk", goal, one_chunk),
                               ("callable_cost", callable_cost, None)]:
        agent, env = _agent(cost, args.seed, config)
        wall, inner = _time(agent, env, args.steps, args.seed)
        results[name] = {"python_ms": 1e3 * float(np.median(wall)),
                         "rust_ms": 1e3 * float(np.median(inner))}
    for r in results.values():
        r["ratio"] = r["python_ms"] / r["rust_ms"]
    results["callable_over_goal_cost_one_chunk"] = (
        results["callable_cost"]["python_ms"] / results["goal_cost_one_chunk"]["python_ms"])
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for name, r in results.items():
            if isinstance(r, dict):
                print(f"{name:22s} median {r['python_ms']:.2f} ms from Python, "
                      f"{r['rust_ms']:.2f} ms in Rust ({r['ratio']:.3f}x)")
        print(f"callable cost / GoalCost at one chunk: "
              f"{results['callable_over_goal_cost_one_chunk']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
