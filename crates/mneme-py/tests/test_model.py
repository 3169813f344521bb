"""mneme.WorldModel: fit, predict (mean, aleatoric, epistemic), log-likelihood, save/load."""

import numpy as np
import pytest

import mneme

CONFIG = {"train": {"max_epochs": 40}}


def data(n=300, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 2))
    y = np.c_[np.sin(2 * x[:, 0]), x[:, 1] * x[:, 0]] + 0.05 * rng.standard_normal((n, 2))
    return x, y


def test_fit_predict_shapes_and_uncertainty():
    x, y = data()
    model = mneme.WorldModel.fit(x, y, config=CONFIG, seed=1)
    assert (model.input_dim, model.output_dim) == (2, 2)
    mean, ale, epi = model.predict(np.array([[0.0, 0.0], [8.0, 8.0]]))
    assert mean.shape == (2, 2) and ale.shape == (2, 2, 2) and epi.shape == (2, 2, 2)
    for cov in (ale, epi):
        np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-12)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
    # More model uncertainty far from the data than inside it.
    assert np.trace(epi[1]) > np.trace(epi[0])
    inside = model.predict(x[:50])[0]
    assert np.sqrt(np.mean((inside - y[:50]) ** 2)) < 0.3
    ll = model.log_likelihood(x[:10], y[:10])
    assert ll.shape == (10,) and np.all(np.isfinite(ll))


def test_same_seed_same_model_and_round_trip(tmp_path):
    x, y = data()
    a = mneme.WorldModel.fit(x, y, config=CONFIG, seed=3)
    # Lists and other dtypes are converted: the same numbers give the same model.
    b = mneme.WorldModel.fit(x.tolist(), y.tolist(), config=CONFIG, seed=3)
    np.testing.assert_array_equal(a.predict(x[:5])[0], b.predict(x[:5].astype(np.float64))[0])
    a.save(tmp_path / "m")
    c = mneme.WorldModel.load(tmp_path / "m")
    for p, q in zip(a.predict(x[:5]), c.predict(x[:5])):
        np.testing.assert_array_equal(p, q)


def test_errors():
    x, y = data(50)
    with pytest.raises(mneme.MnemeError, match="X has 50 rows but Y has 49"):
        mneme.WorldModel.fit(x, y[:49])
    bad = y.copy()
    bad[3, 1] = np.inf
    with pytest.raises(mneme.MnemeError, match="non-finite"):
        mneme.WorldModel.fit(x, bad, config=CONFIG)
    with pytest.raises(mneme.MnemeError, match="unknown field"):
        mneme.WorldModel.fit(x, y, config={"train": {"epochs": 3}})
    model = mneme.WorldModel.fit(x, y, config=CONFIG)
    with pytest.raises(mneme.MnemeError, match="X: expected 2 columns, got shape"):
        model.predict(np.zeros((3, 5)))
    with pytest.raises(mneme.MnemeError, match="expected 2 columns"):
        model.log_likelihood(x, np.zeros((50, 2)).T)
    with pytest.raises(OSError):
        mneme.WorldModel.load("/nonexistent/model")
    with pytest.raises((TypeError, ValueError)):
        model.predict(np.zeros(3))
