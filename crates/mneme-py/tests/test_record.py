"""mneme.RunRecorder and the Reacher benchmark: a run folder like `mneme run`'s."""

import json

import pytest

import mneme
from conftest import CHEAP, PointMass, drive


def recorded_episode(agent, rec, sign: float = 1.0, steps: int = 20) -> None:
    """One point-mass episode driven by `agent` and recorded by `rec` (env "s+1" or "s-1")."""
    env = PointMass(sign)
    obs = env.reset(0.5)
    for _ in range(steps):
        u = agent.act(obs)
        rec.step(agent, f"s{sign:+.0f}", obs, u, [0.0], abs(obs[0]), plan_ms=1.0)
        nxt = env.step(u)
        agent.observe(obs, u, nxt)
        obs = nxt
    agent.end_episode()
    rec.end_episode(agent, None, abs(obs[0]))


def test_recorder_writes_a_run_folder(tmp_path):
    agent = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0], goal=[0.0]), config=CHEAP)
    rec = mneme.RunRecorder(0.1, state_names=["x", "v"])
    for sign in [1.0, 1.0, -1.0, -1.0]:
        recorded_episode(agent, rec, sign)
    assert rec.episodes == 4
    out = tmp_path / "run"
    rec.save(out, agent)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schedule"] == ["s+1", "s+1", "s-1", "s-1"]
    assert summary["dt_s"] == 0.1 and "link_lengths" not in summary
    assert [e["kind"] for e in summary["episodes"]] == ["explore", "mpc", "mpc", "mpc"]
    blocks = {b["block"] for b in summary["memory"]["block_envs"]}
    assert summary["memory"]["blocks"] == len(blocks) == len(agent.memory)
    assert (out / "steps.csv").read_text().splitlines()[0].startswith("episode,step,env,block")
    assert "x,v,u1" in (out / "steps.csv").read_text().splitlines()[0]
    for name in ("config.toml", "memory", "figure.svg", "report.html", "calibration.json"):
        assert (out / name).exists(), name
    assert mneme.Memory.load(out / "memory").blocks == agent.memory.blocks
    with pytest.raises(OSError, match="exists already"):
        rec.save(out, agent)


def test_recorder_errors():
    with pytest.raises(mneme.MnemeError, match="dt must be"):
        mneme.RunRecorder(0.0)
    agent = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0]), config=CHEAP)
    rec = mneme.RunRecorder(0.1, state_names=["x"])
    with pytest.raises(mneme.MnemeError, match="1 state names for an observation of 2"):
        rec.step(agent, "a", [0.0, 0.0], [0.0], [0.0], 0.0)
    rec = mneme.RunRecorder(0.1)
    with pytest.raises(mneme.MnemeError, match="before any step"):
        rec.end_episode(agent, None, 0.0)
    rec.step(agent, "a", [0.0, 0.0], [0.0], [0.0], 0.0)
    with pytest.raises(mneme.MnemeError, match="now says"):
        rec.step(agent, "b", [0.0, 0.0], [0.0], [0.0], 0.0)
    with pytest.raises(mneme.MnemeError, match="call agent.end_episode"):
        rec.end_episode(agent, None, 0.0)
    with pytest.raises(mneme.MnemeError, match="still open"):
        rec.save("/tmp/never", agent)


def test_recorder_follows_an_agent_that_starts_from_a_memory(tmp_path):
    first = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0], goal=[0.0]), config=CHEAP)
    drive(first, PointMass())
    agent = mneme.Agent(2, 1, [-1.0], [1.0], mneme.GoalCost([0], goal=[0.0]), config=CHEAP,
                        memory=first.memory)
    rec = mneme.RunRecorder(0.1)
    recorded_episode(agent, rec)
    assert rec.episodes == 1
    rec.save(tmp_path / "run", agent)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [e["index"] for e in summary["episodes"]] == [0]
    assert summary["episodes"][0]["kind"] == "mpc"
    assert not (tmp_path / "run" / "calibration.json").exists()


@pytest.mark.parametrize("state", ["joints", "observation"])
def test_reacher_benchmark_runs_end_to_end(tmp_path, state):
    from mneme.bench import reacher

    schedule = ["none", "none", "first"]
    agent, rec = reacher.run(0, tmp_path / "r", schedule, config=CHEAP, progress=False,
                             state=state)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["schedule"] == schedule and summary["dt_s"] == pytest.approx(0.02)
    assert all(len(e["blocks_used"]) == 50 for e in summary["episodes"])
    assert summary["episodes"][0]["kind"] == "explore"
    # none (explored, not counted), none (1 earlier), first (0 earlier).
    ok = [int(e["success"]) for e in summary["episodes"]]
    assert reacher.success_by_visit([tmp_path / "r"]).splitlines()[2] == (
        f"| reached (1 runs) | {ok[2]} of 1 | {ok[1]} of 1 |")
    assert reacher.PAPER_SCHEDULE[:4] == ["none", "none", "none", "both"]
    assert len(reacher.PAPER_SCHEDULE) == 18 and set(reacher.PAPER_SCHEDULE) == set(reacher.REGIMES)
    assert reacher.paper_schedule(2)[:8] == ["none"] * 6 + ["both"] * 2
    assert len(reacher.paper_schedule(3)) == 54
    with pytest.raises(ValueError, match="at least 1"):
        reacher.paper_schedule(0)
    assert reacher.main(["--out", str(tmp_path / "x"), "--schedule", "none", "--repeat", "2"]) == 1
    with pytest.raises(ValueError, match="state: expected one of"):
        reacher.run(0, None, schedule, state="pixels")


def test_reacher_true_dynamics_step_as_the_environment_does():
    import gymnasium as gym
    import numpy as np
    from mneme.bench import reacher
    from mneme.envs import PolaritySchedule

    env = PolaritySchedule(gym.make("Reacher-v5"), reacher.REGIMES, ["first"])
    dynamics = reacher.TrueDynamics(env, threads=2)
    one_thread = reacher.TrueDynamics(env, threads=1)
    dynamics.signs = one_thread.signs = np.asarray(reacher.REGIMES["first"])
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=5)
    dynamics.goal = one_thread.goal = obs[4:6]
    s = reacher.joint_state(obs)
    for _ in range(30):
        u = rng.uniform(-1.0, 1.0, 2)
        # The row to check among others (and repeated, as the planner's particles are).
        batch = np.vstack([s, s + 0.1, s])
        pred = dynamics(batch, np.vstack([u, -u, u]))
        obs, *_ = env.step(u)
        nxt = reacher.joint_state(obs, s)
        np.testing.assert_allclose(pred[0], nxt, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(one_thread(batch, np.vstack([u, -u, u])), pred)
        np.testing.assert_array_equal(pred[2], pred[0])
        assert not np.allclose(pred[1], pred[0])
        s = nxt


def test_reacher_oracle_writes_its_episodes(tmp_path):
    import json

    from mneme.bench import reacher

    out = tmp_path / "oracle"
    assert reacher.main(["--oracle", "--schedule", "none,second", "--seed", "2", "--out",
                         str(out), "--quiet", "--config", str(tmp_path / "cheap.toml")]) == 1
    (tmp_path / "cheap.toml").write_text(
        "[mpc.planner.icem]\npopulation_size = 16\nnum_elites = 4\nhorizon = 6\n"
        "num_iterations = 2\n")
    assert reacher.main(["--oracle", "--schedule", "none,second", "--seed", "2", "--out",
                         str(out), "--quiet", "--config", str(tmp_path / "cheap.toml")]) == 0
    summary = json.loads((out / "oracle.json").read_text())
    assert [e["regime"] for e in summary["episodes"]] == ["none", "second"]
    assert all(e["final_distance"] >= 0 and e["plan_ms"] > 0 for e in summary["episodes"])
    reached = sum(e["reached_s"] is not None for e in summary["episodes"])
    assert summary["success"] == reached / 2
    assert reacher.after_two_visits(["a", "a", "b", "a", "b", "b"]) == [
        False, False, False, True, False, True]
    row = reacher.oracle_table([out, out], "x")
    # Two runs of none, second: no regime's third episode.
    assert row.startswith(f"| x (2 runs) | {100 * reached / 2:.0f}% ({2 * reached} of 4) | - |")
    assert reacher.main(["--table", str(out), "--label", "x"]) == 0
    by_visit = reacher.success_by_visit([out]).splitlines()
    assert by_visit[0] == "| earlier episodes of the regime | 0 |"
    assert by_visit[2] == f"| reached (1 runs) | {reached} of 2 |"
    assert reacher.main(["--by-visit", str(out)]) == 0
    assert reacher.main(["--table", str(tmp_path / "none")]) == 1
    # The folder is never overwritten.
    assert reacher.main(["--oracle", "--schedule", "none", "--out", str(out), "--quiet"]) == 1


def test_reacher_configs_parse_as_agent_settings():
    from pathlib import Path

    import mneme

    folder = Path(__file__).resolve().parents[3] / "configs" / "reacher"
    files = sorted(folder.glob("*.toml"))
    assert [f.name for f in files] == ["larger-planner-new-evidence.toml", "larger-planner.toml"]
    for f in files:
        agent = mneme.Agent(4, 2, [-1.0, -1.0], [1.0, 1.0], mneme.GoalCost([0]), config=str(f))
        assert agent.config["mpc"]["planner"]["icem"]["population_size"] == 300


def test_reacher_joint_state_and_cost_agree_with_the_observation():
    import gymnasium as gym
    import numpy as np
    from mneme.bench import reacher

    env = gym.make("Reacher-v5")
    cost = reacher.JointCost(env)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    s = reacher.joint_state(obs)
    cost.goal = obs[4:6]
    np.testing.assert_allclose(cost.fingertip(s[None])[0] - cost.goal, obs[8:10], atol=1e-6)
    for _ in range(40):
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, 2))
        nxt = reacher.joint_state(obs, s)
        assert np.all(np.abs(nxt[:2] - s[:2]) < np.pi)
        np.testing.assert_allclose(nxt[2:], obs[6:8])
        # MuJoCo's body positions in the observation are those before the step's last
        # substep (0.01 s): within the arm's length times the joints' rates times that.
        lag = (cost.l1 + cost.l2) * np.sum(np.abs(nxt[2:])) * 0.01
        cost.goal = obs[4:6]
        np.testing.assert_allclose(cost.fingertip(nxt[None])[0] - cost.goal, obs[8:10],
                                   atol=lag + 1e-6)
        u = rng.uniform(-1.0, 1.0, (1, 2))
        e = cost.fingertip(nxt[None])[0] - cost.goal
        want = np.sum(e ** 2) + 0.01 * np.sum(u ** 2)
        assert cost(nxt[None], u)[0] == pytest.approx(want, rel=1e-12)
        s = nxt
    # Across the branch cut the angle keeps going: pi - 0.05, then a step of +0.1 rad.
    before = np.array([np.cos(np.pi - 0.05), 1.0, np.sin(np.pi - 0.05), 0.0, 0, 0, 0, 0, 0, 0])
    after = before.copy()
    after[[0, 2]] = np.cos(np.pi + 0.05), np.sin(np.pi + 0.05)
    q = reacher.joint_state(after, reacher.joint_state(before))
    assert q[0] == pytest.approx(np.pi + 0.05)
    assert reacher.joint_state(after)[0] == pytest.approx(-np.pi + 0.05)


def test_reacher_cost_of_a_diverged_rollout_is_nan_without_a_warning():
    import warnings

    import gymnasium as gym
    import numpy as np
    from mneme.bench import reacher

    cost = reacher.JointCost(gym.make("Reacher-v5"))
    states = np.array([[np.inf, 0.0, 0.0, 0.0], [0.1, np.nan, 0.0, 0.0], [0.1, 0.2, 0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        costs = cost(states, np.zeros((3, 2)))
    assert np.isnan(costs[:2]).all() and np.isfinite(costs[2])


def test_reacher_forms_one_block_per_regime():
    """The defaults on the paper schedule's first seven episodes (none x 3, both x 3, none):
    one pure block per regime, the return merged into the first. Measured with the default
    Gaussian-process Bayes factor on the first seven episodes of seeds 0-9's full runs: the same
    blocks in 9 of 10 (seed 3 inserts the return; docs/EXPERIMENTS.md, "One smooth function or
    two"; with the held-out test before it, 12 of 12 seeds)."""
    from mneme.bench import reacher

    agent, _ = reacher.run(0, None, reacher.PAPER_SCHEDULE[:7], progress=False)
    assert [b["episodes"] for b in agent.memory.blocks] == [[0, 1, 2, 6], [3, 4, 5]]
