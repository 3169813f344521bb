"""The external benchmark: Gymnasium's ``Reacher-v5`` (MuJoCo) with its actuators' polarity
switched between episodes, the joint-malfunction context of MBCD (Alegre et al. 2021).

Four regimes: ``none`` (as built), ``both``, ``first`` and ``second`` (those joints' actuators
reversed), on a schedule of the paper's shape (``PAPER_SCHEDULE``: the arm's schedule with its
environments e1..e4 mapped to these regimes in order). Each episode is Gymnasium's 50 steps;
the agent plans on the cost ``|fingertip - target|^2 + 0.01 |u|^2``, and an episode succeeds
when the fingertip comes within 1 cm of the target. No setting is tuned to Reacher: the agent
runs at mneme's defaults. What its models see (``state``):

- ``"joints"`` (the default): the joint angles and rates recovered from the observation
  (``q = atan2(sin q, cos q)``, unwrapped along the episode; the models see their cosine and
  sine), the fingertip in the cost by forward kinematics with the link lengths read from the
  MuJoCo model (``JointCost``): the state and the known cost PETS gives its models, and
  ``mneme run`` the arm's;
- ``"observation"``: the 10-dimensional observation itself, the cost on its components 8 and 9
  (``fingertip - target``); the models must then learn the forward kinematics as well.

    python -m mneme.bench.reacher --seed 0 --out runs/reacher/seed-0

writes a run folder like ``mneme run``'s (``summary.json``, ``steps.csv``, the memory, the
figure and the report), which ``mneme table`` and ``mneme report`` read. ``--oracle`` plans
with the same MPC over Reacher's own simulation instead (``TrueDynamics``; no memory) and
writes ``oracle.json``; ``--table DIR...`` pools oracle folders, ``--by-visit DIR...`` tallies
success by the regime's earlier episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Sequence

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import mneme
from mneme.envs import PolaritySchedule

__all__ = [
    "REGIMES", "PAPER_SCHEDULE", "SUCCESS_RADIUS", "STATE_NAMES", "JOINT_NAMES", "STATES",
    "JointCost", "TrueDynamics", "joint_state", "paper_schedule", "run", "run_oracle",
    "oracle_table", "success_by_visit",
]

#: Sign of each actuator per regime.
REGIMES = {"none": (1.0, 1.0), "both": (-1.0, -1.0), "first": (-1.0, 1.0), "second": (1.0, -1.0)}
#: The arm experiment's schedule (e1 e1 e1 e2 e2 e2 e1 e3 ...) over the four regimes.
PAPER_SCHEDULE = [
    ["none", "both", "first", "second"][int(e[1]) - 1]
    for e in "e1 e1 e1 e2 e2 e2 e1 e3 e3 e3 e1 e4 e4 e4 e2 e3 e4 e1".split()
]


def paper_schedule(repeat: int = 1) -> list[str]:
    """The paper-shaped schedule with every episode repeated ``repeat`` times (stays ``repeat``
    times longer: a Reacher regime needs about 1000 transitions before MPC over its model
    reaches the target, see docs/EXPERIMENTS.md)."""
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1, got {repeat}")
    return [regime for regime in PAPER_SCHEDULE for _ in range(repeat)]


#: Success: the fingertip within this distance of the target (m).
SUCCESS_RADIUS = 0.01
#: Reacher-v5's observation components.
STATE_NAMES = ["cos_q1", "cos_q2", "sin_q1", "sin_q2", "goal_x", "goal_y",
               "qd1", "qd2", "dx", "dy"]
#: The action weight of the task's cost.
ACTION_WEIGHT = 0.01
#: The task's cost on the observation: components ``fingertip - target``, goal 0.
COST = dict(indices=[8, 9], goal=[0.0, 0.0], action_weight=ACTION_WEIGHT)
#: The joint state's components (``state="joints"``): angles (rad) and rates (rad/s).
JOINT_NAMES = ["q1", "q2", "qd1", "qd2"]
#: What the agent's models may see: the joint state or the observation.
STATES = ("joints", "observation")


def joint_state(obs: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """``[q1, q2, qd1, qd2]`` from a Reacher-v5 observation; with ``previous`` (the state one
    step before) the angles are unwrapped to lie within pi of it, so that a step's change of
    angle is its true change."""
    q = np.arctan2(obs[2:4], obs[0:2])
    if previous is not None:
        q = previous[:2] + np.angle(np.exp(1j * (q - previous[:2])))
    return np.array([q[0], q[1], obs[6], obs[7]])


class JointCost:
    """The task's cost on joint states, batched: ``|fingertip - goal|^2 + 0.01 |u|^2`` with
    the fingertip ``l1 (cos q1, sin q1) + l2 (cos(q1 + q2), sin(q1 + q2))``, the link lengths
    (m) read from the MuJoCo model of ``env`` (bodies ``body1`` and ``fingertip``). ``goal``
    (m) is set at every reset."""

    def __init__(self, env: gym.Env):
        model = env.unwrapped.model
        self.l1 = float(np.linalg.norm(model.body("body1").pos[:2]))
        self.l2 = float(np.linalg.norm(model.body("fingertip").pos[:2]))
        self.goal = np.zeros(2)

    def fingertip(self, states: np.ndarray) -> np.ndarray:
        """Fingertip positions ``(N, 2)`` (m) of joint states ``(N, >= 2)``; NaN where an angle
        is not finite (a rollout that diverged, whose cost the planner ranks last: expected, so
        NumPy's warning is silenced)."""
        q1, q12 = states[:, 0], states[:, 0] + states[:, 1]
        with np.errstate(invalid="ignore"):
            return np.stack([self.l1 * np.cos(q1) + self.l2 * np.cos(q12),
                             self.l1 * np.sin(q1) + self.l2 * np.sin(q12)], axis=1)

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        e = self.fingertip(states) - self.goal
        return np.sum(e * e, axis=1) + ACTION_WEIGHT * np.sum(actions * actions, axis=1)


class TrueDynamics:
    """Reacher-v5's own MuJoCo simulation as batched dynamics on joint states, for
    :class:`mneme.Mpc` (the oracle): each row's joint angles and rates are set (the target where
    the episode put it, ``goal``), its action multiplied by the regime's ``signs``, and the
    environment's ``frame_skip`` substeps run by ``mujoco.rollout`` on ``threads`` threads
    (default: one per CPU; the rows are independent, so any count gives the same states): the
    same next state as ``env.step`` from that state. Rows that repeat (the planner's particles,
    identical for a deterministic system) are simulated once."""

    def __init__(self, env: gym.Env, threads: int | None = None):
        threads = threads or os.cpu_count() or 1
        self.model = env.unwrapped.model
        self._datas = [mujoco.MjData(self.model) for _ in range(threads)]
        self._pool = rollout.Rollout(nthread=threads)
        self.frame_skip = int(env.unwrapped.frame_skip)
        self.signs = np.ones(self.model.nu)
        self.goal = np.zeros(2)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._template = np.zeros(mujoco.mj_stateSize(self.model, self._spec))
        mujoco.mj_getState(self.model, self._datas[0], self._template, self._spec)
        # The full-physics state is [time, qpos, qvel, ...].
        self._qpos = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_TIME)
        self._qvel = self._qpos + self.model.nq

    def __call__(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        # Deterministic: the particles' identical rows are simulated once.
        rows, inverse = np.unique(np.hstack([states, actions]), axis=0, return_inverse=True)
        states, actions = rows[:, :states.shape[1]], rows[:, states.shape[1]:]
        n = len(states)
        initial = np.tile(self._template, (n, 1))
        initial[:, self._qpos:self._qpos + 2] = states[:, :2]
        initial[:, self._qpos + 2:self._qpos + 4] = self.goal
        initial[:, self._qvel:self._qvel + 2] = states[:, 2:4]
        control = np.repeat((actions * self.signs)[:, None, :], self.frame_skip, axis=1)
        final = self._pool.rollout(self.model, self._datas, initial, control)[0][:, -1]
        return np.column_stack([final[:, self._qpos:self._qpos + 2],
                                final[:, self._qvel:self._qvel + 2]])[inverse.ravel()]


def distance(obs: np.ndarray) -> float:
    """Fingertip-to-target distance (m) from a Reacher-v5 observation."""
    return float(np.hypot(obs[8], obs[9]))


def outcome(reached: float | None, obs: np.ndarray) -> str:
    """An episode's end for the progress line: when it reached the target, and the distance."""
    return (f"{'reached in %.2f s' % reached if reached is not None else 'missed'} "
            f"({distance(obs):.3f} m)")


def run(
    seed: int,
    out: Path | None,
    schedule: Sequence[str] = PAPER_SCHEDULE,
    config: dict | str | None = None,
    progress: bool = True,
    state: str = "joints",
) -> tuple[mneme.Agent, mneme.RunRecorder]:
    """Runs the benchmark for ``seed`` on ``schedule`` (regime names), the models seeing
    ``state`` (one of ``STATES``), and, when ``out`` is given, writes the run folder there.
    Returns the agent and the recorder."""
    if state not in STATES:
        raise ValueError(f"state: expected one of {list(STATES)}, got {state!r}")
    env = PolaritySchedule(gym.make("Reacher-v5"), REGIMES, schedule)
    space = env.action_space
    joints = state == "joints"
    cost = JointCost(env) if joints else None
    agent = mneme.Agent(
        len(JOINT_NAMES) if joints else env.observation_space.shape[0],
        space.shape[0],
        space.low,
        space.high,
        cost if joints else mneme.GoalCost(**COST),
        config=config,
        seed=seed,
        angle_dims=[0, 1] if joints else None,
    )
    dt = float(env.unwrapped.dt)
    recorder = mneme.RunRecorder(dt, state_names=JOINT_NAMES if joints else STATE_NAMES)
    started = time.perf_counter()
    for episode in range(len(schedule)):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        regime, target = info["regime"], obs[4:6].copy()
        s = joint_state(obs) if joints else obs
        if joints:
            cost.goal = target
        reached = None
        for t in range(env.spec.max_episode_steps or 50):
            clock = time.perf_counter()
            action = agent.act(s)
            plan_ms = (time.perf_counter() - clock) * 1e3
            recorder.step(agent, regime, s, action, target, distance(obs),
                          plan_ms=plan_ms, point=target + obs[8:10])
            next_obs, _, terminated, truncated, info = env.step(action)
            next_s = joint_state(next_obs, s) if joints else next_obs
            agent.observe(s, action, next_s)
            obs, s = next_obs, next_s
            if reached is None and distance(obs) < SUCCESS_RADIUS:
                reached = (t + 1) * dt
            if terminated or truncated:
                break
        decision = agent.end_episode()
        recorder.end_episode(agent, reached, distance(obs))
        if progress:
            print(f"ep {episode} {regime}: {outcome(reached, obs)}, {decision['action']} "
                  f"block {decision['block']} [{time.perf_counter() - started:.0f} s]",
                  file=sys.stderr, flush=True)
    if out is not None:
        recorder.save(out, agent)
    return agent, recorder


def run_oracle(
    seed: int,
    schedule: Sequence[str] = PAPER_SCHEDULE,
    config: dict | str | None = None,
    progress: bool = True,
) -> list[dict]:
    """MPC over Reacher's true dynamics (:class:`TrueDynamics`, told each episode's regime)
    with the agent's planner and settings (``config``), on the same episodes as :func:`run`
    for ``seed``: what the planner reaches under the task's cost when the model is exact.
    Returns one record per episode: ``regime``, ``reached_s`` (the time the fingertip first
    came within ``SUCCESS_RADIUS``, or None), ``final_distance`` (m) and ``plan_ms`` (median
    per step)."""
    env = PolaritySchedule(gym.make("Reacher-v5"), REGIMES, schedule)
    space = env.action_space
    cost, dynamics = JointCost(env), TrueDynamics(env)
    mpc = mneme.Mpc(len(JOINT_NAMES), space.shape[0], space.low, space.high, cost, dynamics,
                    config=config, seed=seed)
    dt = float(env.unwrapped.dt)
    records = []
    for episode in range(len(schedule)):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        regime = info["regime"]
        cost.goal = dynamics.goal = obs[4:6].copy()
        dynamics.signs = np.asarray(REGIMES[regime])
        mpc.reset()
        s, reached, times = joint_state(obs), None, []
        for t in range(env.spec.max_episode_steps or 50):
            clock = time.perf_counter()
            action = mpc.act(s)
            times.append((time.perf_counter() - clock) * 1e3)
            obs, _, terminated, truncated, _ = env.step(action)
            s = joint_state(obs, s)
            if reached is None and distance(obs) < SUCCESS_RADIUS:
                reached = (t + 1) * dt
            if terminated or truncated:
                break
        records.append(dict(regime=regime, reached_s=reached,
                            final_distance=distance(obs), plan_ms=float(np.median(times))))
        if progress:
            print(f"ep {episode} {regime}: {outcome(reached, obs)}", file=sys.stderr,
                  flush=True)
    return records


def earlier_episodes(regimes: Sequence[str]) -> list[int]:
    """For each episode, how many earlier episodes its regime had had."""
    seen: dict[str, int] = {}
    counts = []
    for regime in regimes:
        counts.append(seen.get(regime, 0))
        seen[regime] = counts[-1] + 1
    return counts


def after_two_visits(regimes: Sequence[str]) -> list[bool]:
    """For each episode, whether its regime had been met in two earlier episodes (the
    episodes ``mneme table``'s "after two visits" counts)."""
    return [k >= 2 for k in earlier_episodes(regimes)]


def oracle(seed: int, out: Path, schedule: Sequence[str], config: dict | str | None,
           progress: bool = True) -> None:
    """:func:`run_oracle`, its episodes and success written to ``out/oracle.json``."""
    if out.exists():
        raise ValueError(f"{out}: already exists; give a new run folder")
    records = run_oracle(seed, schedule, config, progress)
    summary = dict(seed=seed, success_radius=SUCCESS_RADIUS, episodes=records,
                   success=sum(r["reached_s"] is not None for r in records) / len(records),
                   median_final_distance=float(np.median([r["final_distance"]
                                                          for r in records])))
    out.mkdir(parents=True)
    (out / "oracle.json").write_text(json.dumps(summary, indent=1))
    print(f"oracle: success {summary['success']:.2f} of {len(records)} episodes, median final "
          f"distance {summary['median_final_distance']:.4f} m", file=sys.stderr)


def oracle_table(folders: Sequence[Path], label: str) -> str:
    """A Markdown row pooling the ``oracle.json`` of ``folders``: success of all episodes and
    after two visits, the median final distance and the median time per planned step."""
    runs = [json.loads((Path(f) / "oracle.json").read_text())["episodes"] for f in folders]
    episodes = [e for r in runs for e in r]
    later = [e for r in runs
             for e, k in zip(r, after_two_visits([e["regime"] for e in r])) if k]
    reached = sum(e["reached_s"] is not None for e in episodes)
    reached_later = sum(e["reached_s"] is not None for e in later)
    later = len(later)
    final = np.median([e["final_distance"] for e in episodes])
    plan = np.median([e["plan_ms"] for e in episodes])

    def share(k: int, n: int) -> str:
        return f"{100 * k / n:.0f}% ({k} of {n})" if n else "-"

    return (f"| {label} ({len(runs)} runs) | {share(reached, len(episodes))} | "
            f"{share(reached_later, later)} | {100 * final:.1f} cm | {plan:.0f} ms |")


def success_by_visit(folders: Sequence[Path], cap: int = 8) -> str:
    """Success of MPC episodes by how many earlier episodes their regime had had (``cap`` and
    more pooled), over run folders of :func:`run` (``summary.json``) or :func:`oracle`
    (``oracle.json``): a Markdown table, one column per count."""
    hits: dict[int, list[int]] = {}
    for folder in map(Path, folders):
        if (folder / "summary.json").exists():
            episodes = [(e["env"], e["kind"] == "mpc", e["success"]) for e in
                        json.loads((folder / "summary.json").read_text())["episodes"]]
        else:
            episodes = [(e["regime"], True, e["reached_s"] is not None) for e in
                        json.loads((folder / "oracle.json").read_text())["episodes"]]
        ks = earlier_episodes([regime for regime, _, _ in episodes])
        for k, (_, planned, success) in zip(ks, episodes):
            if planned:
                tally = hits.setdefault(min(k, cap), [0, 0])
                tally[0] += bool(success)
                tally[1] += 1
    counts = sorted(hits)
    head = " | ".join(f"{k}{'+' if k == cap else ''}" for k in counts)
    row = " | ".join(f"{hits[k][0]} of {hits[k][1]}" for k in counts)
    return (f"| earlier episodes of the regime | {head} |\n"
            f"| --- | {' | '.join('---' for _ in counts)} |\n"
            f"| reached ({len(folders)} runs) | {row} |")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mneme.bench.reacher", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="the run's one seed (default 0)")
    parser.add_argument("--out", type=Path,
                        help="the run folder to write (must not exist; required unless "
                             "--table or --by-visit)")
    parser.add_argument("--schedule", default=None,
                        help="comma-separated regimes (default: the paper's 18 episodes)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="repeat every episode of the paper's schedule this many times "
                             "(longer stays; default 1)")
    parser.add_argument("--config", default=None, help="agent settings (a TOML file)")
    parser.add_argument("--state", choices=STATES, default="joints",
                        help="what the models see: the joint angles and rates (default) or "
                             "the 10-D observation")
    parser.add_argument("--oracle", action="store_true",
                        help="plan over the true simulation instead of learned models (no "
                             "memory); writes oracle.json in --out")
    parser.add_argument("--table", type=Path, nargs="+", metavar="DIR",
                        help="print the Markdown row of --oracle folders DIR... (labelled by "
                             "--label) instead of running")
    parser.add_argument("--label", default="oracle", help="the --table row's label")
    parser.add_argument("--by-visit", type=Path, nargs="+", metavar="DIR",
                        help="print the success of run or --oracle folders DIR... by the "
                             "regime's earlier episodes instead of running")
    parser.add_argument("--quiet", action="store_true", help="no line per episode")
    args = parser.parse_args(argv)
    try:
        if args.table:
            print("| runs | success of episodes | after two visits | final distance, median "
                  "| time per step, median |\n| --- | --- | --- | --- | --- |")
            print(oracle_table(args.table, args.label))
            return 0
        if args.by_visit:
            print(success_by_visit(args.by_visit))
            return 0
        if args.out is None:
            raise ValueError("--out: the run folder to write is required")
        if args.schedule and args.repeat != 1:
            raise ValueError("give --schedule or --repeat, not both")
        schedule = args.schedule.split(",") if args.schedule else paper_schedule(args.repeat)
        if args.oracle:
            oracle(args.seed, args.out, schedule, args.config, progress=not args.quiet)
        else:
            run(args.seed, args.out, schedule, args.config, progress=not args.quiet,
                state=args.state)
    except (ValueError, OSError, RuntimeError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
