"""Time per MPC control step at an equal budget: mneme against mbrl-lib 0.2.0 (PETS). README's
claims about mbrl-lib's speed refer to this comparison.

The budget, identical for both:

* population 100, 3 CEM/iCEM iterations, planning horizon 30, 5 particles (trajectory
  sampling: every action sequence rolled out 5 times with sampled transitions), replanning
  every step;
* ONE probabilistic network, 3 hidden layers x 64 units, SiLU (mbrl-lib: ``GaussianMLP`` with
  ``ensemble_size=1, num_layers=3, hid_size=64``, SiLU, delta targets and normalised inputs as
  in PETS; mneme: ``memory.model.network`` ``hidden_layers=3, hidden_width=64,
  activation="silu"``, its defaults, with its Bayesian last layer and full-covariance noise);
* ONE thread on the CPU (``torch.set_num_threads(1)``; mneme: ``mpc.rollout.threads = 1``);
* a 3-dof arm's sizes: observation 6 (positions and velocities of three damped double
  integrators), action 3 in [-1, 1]^3, cost ``|obs[:3] - goal|^2 + 0.01 |u|^2`` per predicted
  step (``mneme.GoalCost``; mbrl-lib: a torch ``reward_fn`` returning minus that cost).

mbrl-lib runs with two optimizers: PETS's ``CEMOptimizer`` (elite ratio 0.1, alpha 0.1, the
mean of the elites executed: 3 x 100 = 300 sequences per action) and its ``ICEMOptimizer`` at
mneme's iCEM settings (10 elites, decay 1.25, 30% of the elites kept, colored-noise exponent
2): mneme samples 100 + 80 + 64 = 244 sequences per action, its kept elites and mean sample
included, mbrl-lib's iCEM adds them to the same populations (251). Each row gives the
sequences it evaluated per action.

Both models fit the same 500 random transitions of that system (drawn from ``--seed``): mneme
as the agent's first (exploration) episode, given to ``Agent.observe`` and ended by
``end_episode``; mbrl-lib with its ``ModelTrainer`` at mneme's training settings (batch 32,
learning rate 3e-3, weight decay 1e-4, 15% held out, at most 400 epochs, patience 50). Then
each drives the true system from the same start towards the same goal, and only the action
computation is timed (mneme: the wall time of ``Agent.act``, not the memory's per-step update
in ``Agent.observe``; mbrl-lib: ``TrajectoryOptimizerAgent.act``), after 5 warm-up steps:
the median and p90 ms per action over ``--steps`` steps, and mbrl-lib's median over mneme's.

The numbers depend on the machine (CPU, its vector instructions, load): the JSON records the
processor and the CPU count; compare only numbers measured on one machine.

mbrl-lib is optional (``pip install mbrl==0.2.0 torch``); without it only mneme is timed.
mbrl 0.2.0 pins hydra-core 1.0.3, which does not import on Python 3.11+, and gymnasium 0.26.3
(``mneme.bench.reacher`` needs 1.x): give it a Python <= 3.10 environment of its own, with
mneme installed there too.

    python -m mneme.bench.peer [--steps 50] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import sys
import time
from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np

import mneme

OBS, ACT = 6, 3
POPULATION, ELITES, ITERATIONS, HORIZON, PARTICLES = 100, 10, 3, 30, 5
LAYERS, WIDTH = 3, 64
ACTION_WEIGHT = 0.01
GOAL = (0.3, -0.2, 0.1)  # the target of obs[:3]
ROWS, WARMUP = 500, 5
INSTALL = "pip install mbrl==0.2.0 torch"

MNEME_CONFIG = {
    "mpc": {
        "planner": {"icem": {"population_size": POPULATION, "num_elites": ELITES,
                             "num_iterations": ITERATIONS, "horizon": HORIZON}},
        "rollout": {"num_particles": PARTICLES, "threads": 1},
    },
    "memory": {"model": {"network": {"hidden_layers": LAYERS, "hidden_width": WIDTH,
                                     "activation": "silu"}}},
}


def system(dt: float = 0.05, damping: float = 1.0, gain: float = 2.0):
    """``x' = A x + B u``: three damped double integrators, ``x = [q (3), qd (3)]``."""
    eye, zero = np.eye(ACT), np.zeros((ACT, ACT))
    a = np.block([[eye, dt * eye], [zero, (1.0 - damping * dt) * eye]])
    b = np.vstack([0.5 * gain * dt**2 * eye, gain * dt * eye])
    return a, b


def transitions(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ROWS`` random transitions (states, actions, next states) with a little noise."""
    rng = np.random.default_rng(seed)
    a, b = system()
    x = rng.normal(0.0, 0.5, (ROWS, OBS))
    u = rng.uniform(-1.0, 1.0, (ROWS, ACT))
    return x, u, x @ a.T + u @ b.T + rng.normal(0.0, 0.01, (ROWS, OBS))


def closed_loop(act: Callable, observe: Optional[Callable], steps: int, seed: int):
    """Drives the true system with ``act`` for ``WARMUP + steps`` steps; returns the seconds of
    every timed ``act`` and the final distance of ``obs[:3]`` to the goal."""
    a, b = system()
    x = np.concatenate([np.random.default_rng(seed + 1).uniform(-0.5, 0.5, ACT), np.zeros(ACT)])
    seconds = []
    for t in range(WARMUP + steps):
        clock = time.perf_counter()
        u = act(x)
        if t >= WARMUP:
            seconds.append(time.perf_counter() - clock)
        u = np.asarray(u, dtype=np.float64)
        nxt = a @ x + b @ u
        if observe is not None:
            observe(x, u, nxt)
        x = nxt
    return seconds, float(np.linalg.norm(x[:ACT] - GOAL))


def summary(seconds: list, distance: float, sequences: float) -> dict:
    """The row of one planner: median and p90 ms per action, sequences per action, distance."""
    ms = 1e3 * np.asarray(seconds)
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "sequences_per_action": sequences, "final_distance": distance}


def time_mneme(data, steps: int, seed: int) -> dict:
    """mneme: the rows as one exploration episode, then ``Agent.act`` timed."""
    cost = mneme.GoalCost(list(range(ACT)), goal=list(GOAL), action_weight=ACTION_WEIGHT)
    agent = mneme.Agent(OBS, ACT, -np.ones(ACT), np.ones(ACT), cost, config=MNEME_CONFIG,
                        seed=seed)
    for x, u, y in zip(*data):
        agent.observe(x, u, y)
    agent.end_episode()  # fits the memory's first model, so that every later act plans
    icem = agent.config["mpc"]["planner"]["icem"]
    sequences = sum(max(2 * icem["num_elites"],
                        math.ceil(icem["population_size"] / icem["population_decay_factor"] ** i))
                    for i in range(icem["num_iterations"]))
    return summary(*closed_loop(agent.act, agent.observe, steps, seed), sequences)


def time_mbrl(data, steps: int, seed: int) -> dict:
    """mbrl-lib 0.2.0: a PETS model and ``TrajectoryOptimizerAgent`` built as its examples build
    them (no hydra run), fitted on the rows, then ``act`` timed with CEM and with iCEM."""
    import gymnasium
    import omegaconf
    import torch

    import mbrl.models as models
    import mbrl.planning as planning
    from mbrl.util.common import get_basic_buffer_iterators
    from mbrl.util.replay_buffer import ReplayBuffer

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    net = models.GaussianMLP(OBS + ACT, OBS, "cpu", num_layers=LAYERS, ensemble_size=1,
                             hid_size=WIDTH, activation_fn_cfg={"_target_": "torch.nn.SiLU"})
    dynamics = models.OneDTransitionRewardModel(net, target_is_delta=True, normalize=True,
                                                normalize_double_precision=True,
                                                learned_rewards=False)
    x, u, y = data
    buffer = ReplayBuffer(ROWS, (OBS,), (ACT,), rng=np.random.default_rng(seed))
    no = np.zeros(ROWS, dtype=bool)
    buffer.add_batch(x, u, y, np.zeros(ROWS), no, no)
    dynamics.update_normalizer(buffer.get_all())
    train, held_out = get_basic_buffer_iterators(buffer, batch_size=32, val_ratio=0.15,
                                                 ensemble_size=1)
    models.ModelTrainer(dynamics, optim_lr=3e-3, weight_decay=1e-4).train(
        train, dataset_val=held_out, num_epochs=400, patience=50, silent=True)

    goal = torch.tensor(GOAL, dtype=torch.float32)

    def reward_fn(actions, next_obs):
        cost = ((next_obs[:, :ACT] - goal) ** 2).sum(1) + ACTION_WEIGHT * (actions**2).sum(1)
        return -cost.view(-1, 1)

    def termination_fn(actions, next_obs):
        return torch.zeros(len(next_obs), 1, dtype=torch.bool)

    env = SimpleNamespace(  # ModelEnv reads only the two spaces of the environment
        observation_space=gymnasium.spaces.Box(-np.inf, np.inf, (OBS,), np.float32),
        action_space=gymnasium.spaces.Box(-1.0, 1.0, (ACT,), np.float32))
    generator = torch.Generator(device="cpu")
    generator.manual_seed(seed)
    model_env = models.ModelEnv(env, dynamics, termination_fn, reward_fn, generator=generator)

    def timed(optimizer: dict) -> dict:
        agent = planning.TrajectoryOptimizerAgent(
            omegaconf.OmegaConf.create(optimizer), [-1.0] * ACT, [1.0] * ACT,
            planning_horizon=HORIZON, replan_freq=1, keep_last_solution=True)
        agent.set_trajectory_eval_fn(lambda obs, sequences: model_env.evaluate_action_sequences(
            sequences, initial_state=obs, num_particles=PARTICLES))
        agent.reset()
        evaluated = []  # the population of every iteration, through the optimizer's callback

        def act(obs):
            return agent.act(obs, optimizer_callback=lambda population, values, i:
                             evaluated.append(len(population)))

        seconds, distance = closed_loop(act, None, steps, seed)
        return summary(seconds, distance, sum(evaluated) / (WARMUP + steps))

    common = {"num_iterations": ITERATIONS, "elite_ratio": ELITES / POPULATION,
              "population_size": POPULATION, "alpha": 0.1, "lower_bound": "???",
              "upper_bound": "???", "return_mean_elites": True, "device": "cpu"}
    optimizers = {
        "cem": {"_target_": "mbrl.planning.CEMOptimizer", "clipped_normal": False, **common},
        "icem": {"_target_": "mbrl.planning.ICEMOptimizer", "population_decay_factor": 1.25,
                 "colored_noise_exponent": 2.0, "keep_elite_frac": 0.3, **common},
    }
    return {name: timed(optimizer) for name, optimizer in optimizers.items()}


def peer_missing() -> Optional[str]:
    """Why mbrl-lib cannot be timed here, or None."""
    try:
        importlib.import_module("mbrl.planning")
        importlib.import_module("mbrl.util.common")
    except Exception as e:  # not only ImportError: hydra 1.0.3 raises ValueError on 3.11+
        return f"{type(e).__name__}: {e}"
    return None


def machine() -> dict:
    """``platform.processor()``, the CPU's model name (from /proc/cpuinfo where there is one),
    the CPU count and the Python version."""
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f
                          if line.startswith("model name")), "")
    except OSError:
        pass
    return {"processor": platform.processor(), "cpu_model": model, "machine": platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mneme.bench.peer", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50, help="timed control steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be at least 1")
    data = transitions(args.seed)
    result = {
        "budget": {"population": POPULATION, "iterations": ITERATIONS, "horizon": HORIZON,
                   "particles": PARTICLES, "networks": 1, "hidden_layers": LAYERS,
                   "hidden_width": WIDTH, "activation": "silu", "threads": 1, "device": "cpu",
                   "observation_dim": OBS, "action_dim": ACT, "training_rows": ROWS,
                   "warmup_steps": WARMUP, "timed_steps": args.steps},
        "machine": machine(),
        "mneme": time_mneme(data, args.steps, args.seed),
    }
    missing = peer_missing()
    if missing is None:
        import mbrl

        result["mbrl_version"] = mbrl.__version__
        result["mbrl"] = time_mbrl(data, args.steps, args.seed)
        for row in result["mbrl"].values():
            row["ratio_to_mneme"] = row["median_ms"] / result["mneme"]["median_ms"]
    else:
        result["mbrl"] = None
        result["mbrl_missing"] = f"{missing}; install the peer with: {INSTALL}"
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    m = result["machine"]
    print(f"population {POPULATION}, {ITERATIONS} iterations, horizon {HORIZON}, {PARTICLES} "
          f"particles, 1 network {LAYERS}x{WIDTH} SiLU, 1 thread; "
          f"{m['cpu_model'] or m['processor']}, {m['cpu_count']} CPUs")
    rows = [("mneme (iCEM)", result["mneme"])]
    if result["mbrl"] is not None:
        rows += [(f"mbrl-lib {result['mbrl_version']} {name.upper()}", row)
                 for name, row in result["mbrl"].items()]
    for name, row in rows:
        ratio = f", {row['ratio_to_mneme']:.2f}x mneme" if "ratio_to_mneme" in row else ""
        print(f"{name:22s} median {row['median_ms']:7.2f} ms, p90 {row['p90_ms']:7.2f} ms "
              f"({row['sequences_per_action']:.0f} sequences/action{ratio}; "
              f"final distance {row['final_distance']:.3f})")
    if result["mbrl"] is None:
        print(f"mbrl-lib not timed ({missing}); install the peer with: {INSTALL} "
              f"(Python <= 3.10, an environment of its own)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
