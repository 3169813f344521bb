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


def test_reacher_benchmark_runs_end_to_end(tmp_path):
    from mneme.bench import reacher

    schedule = ["none", "none", "first"]
    agent, rec = reacher.run(0, tmp_path / "r", schedule, config=CHEAP, progress=False)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["schedule"] == schedule and summary["dt_s"] == pytest.approx(0.02)
    assert all(len(e["blocks_used"]) == 50 for e in summary["episodes"])
    assert summary["episodes"][0]["kind"] == "explore"
    assert reacher.PAPER_SCHEDULE[:4] == ["none", "none", "none", "both"]
    assert len(reacher.PAPER_SCHEDULE) == 18 and set(reacher.PAPER_SCHEDULE) == set(reacher.REGIMES)
    assert reacher.paper_schedule(2)[:8] == ["none"] * 6 + ["both"] * 2
    assert len(reacher.paper_schedule(3)) == 54
    with pytest.raises(ValueError, match="at least 1"):
        reacher.paper_schedule(0)
    assert reacher.main(["--out", str(tmp_path / "x"), "--schedule", "none", "--repeat", "2"]) == 1
