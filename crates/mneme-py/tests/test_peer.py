"""mneme.bench.peer: the equal-budget speed comparison runs, and says how to get the peer."""

import json

from mneme.bench import peer


def test_peer_times_mneme_and_names_the_peer_install(capsys):
    assert peer.main(["--steps", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["budget"]["population"] == 100 and out["budget"]["networks"] == 1
    row = out["mneme"]
    assert 0 < row["median_ms"] <= row["p90_ms"]
    assert row["sequences_per_action"] == 244
    if out["mbrl"] is None:
        assert "pip install mbrl==0.2.0" in out["mbrl_missing"]


def test_peer_refuses_no_steps(capsys):
    try:
        peer.main(["--steps", "0"])
    except SystemExit as e:
        assert e.code == 2
    else:
        raise AssertionError("--steps 0 was accepted")
    assert "--steps must be at least 1" in capsys.readouterr().err
