"""GRNN (Specht 1991) and the validation protocols of Otte 2016 against analytic values."""

import json
import math

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.estimation import (
    SPREADS,
    fit_grnn,
    grnn_predict,
    group_splits,
    leave_one_group_out,
    leave_one_modulus_out,
    leave_one_trajectory_out,
    rrsv,
    rrsv_masks,
    rrsv_per_modulus,
    spread_search,
    synthetic_dataset,
)


def test_three_point_case_by_hand():
    # x = 0, 1, 2 with y = 0, 1, 4; query 0.5, σ = 1:
    # weights e^-1/8, e^-1/8, e^-9/8 → ŷ = (1 + 4/e) / (2 + 1/e) = (e + 4) / (2e + 1)
    X, y = np.array([[0.0], [1.0], [2.0]]), np.array([0.0, 1.0, 4.0])
    got = grnn_predict(X, y, np.array([[0.5]]), spread=1.0)[0]
    assert got == pytest.approx((math.e + 4) / (2 * math.e + 1), rel=1e-12)
    # fitted model with normalisation off gives the same
    assert fit_grnn(X, y, 1.0, normalise=False).predict([[0.5]])[0] == pytest.approx(got, rel=1e-12)


def test_spread_limits_nearest_neighbour_and_mean():
    X, y = np.array([[0.0], [1.0], [2.0]]), np.array([0.0, 1.0, 4.0])
    q = np.array([[0.4], [1.7], [50.0]])
    # tiny σ: nearest training target, with no 0/0 even 50 units away (e^-1e9 underflows)
    np.testing.assert_allclose(grnn_predict(X, y, q, 1e-3), [0.0, 4.0, 4.0])
    # huge σ: the mean of the targets
    np.testing.assert_allclose(grnn_predict(X, y, q, 1e6), [5 / 3] * 3, rtol=1e-9)


def test_smooth_function_matches_gaussian_smoothing():
    # Dense uniform samples: the GRNN is the Nadaraya–Watson estimate, i.e. f convolved with
    # the Gaussian N(0, σ²); for f = sin that is sin(x)·exp(−σ²/2) away from the edges.
    x = np.linspace(0.0, 6 * np.pi, 1200)
    sigma = 0.3
    xq = np.linspace(2 * np.pi, 4 * np.pi, 97)
    got = grnn_predict(x[:, None], np.sin(x), xq[:, None], sigma)
    np.testing.assert_allclose(got, np.sin(xq) * math.exp(-(sigma**2) / 2), atol=2e-4)
    assert np.max(np.abs(got - np.sin(xq))) < 0.05


def test_zscore_is_fitted_on_training_data_only():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 3)) * [1.0, 10.0, 1e-3] + [0, 5, 1]
    y = rng.normal(size=40)
    m = fit_grnn(X, y, 0.7)
    np.testing.assert_allclose(m.mean, X.mean(0))
    np.testing.assert_allclose(m.scale, X.std(0))
    np.testing.assert_allclose(m.Z.std(0), 1.0)
    # same as the un-normalised GRNN on hand-scaled features
    q = rng.normal(size=(5, 3))
    ref = grnn_predict((X - X.mean(0)) / X.std(0), y, (q - X.mean(0)) / X.std(0), 0.7)
    np.testing.assert_allclose(m.predict(q), ref, rtol=1e-12)


def _reference_rrsv(Z, y, masks, spreads):
    out = np.empty((len(spreads), len(masks)))
    for r, tr in enumerate(masks):
        for s, sig in enumerate(spreads):
            pred = fit_grnn(Z[tr], y[tr], sig, normalise=False).predict(Z[~tr])
            out[s, r] = np.sqrt(np.mean((pred - y[~tr]) ** 2))
    return out


def test_fast_rrsv_equals_per_repeat_reference():
    rng = np.random.default_rng(7)
    X = rng.normal(size=(80, 4)) * [1, 3, 0.5, 2]
    y = np.sin(X[:, 0]) + 0.1 * X[:, 1] ** 2
    spreads = [0.02, 0.2, 1.0, 4.0]  # 0.02 forces the exact float64 path for most samples
    res = spread_search(X, y, np.random.default_rng(11), spreads=spreads, n_repeats=25)
    masks = rrsv_masks(80, 25, np.random.default_rng(11))
    Z = (X - X.mean(0)) / X.std(0)
    np.testing.assert_allclose(res.rmse, _reference_rrsv(Z, y, masks, spreads), rtol=2e-5)
    assert (res.n_train, res.n_test) == (60, 20)


def test_per_split_normalisation_equals_reference():
    rng = np.random.default_rng(8)
    X = rng.normal(size=(50, 3))
    y = X @ [1.0, -2.0, 0.5]
    res = spread_search(X, y, np.random.default_rng(2), spreads=[0.5, 2.0], n_repeats=6, normalisation="per_split")
    masks = rrsv_masks(50, 6, np.random.default_rng(2))
    for r, tr in enumerate(masks):
        for s, sig in enumerate([0.5, 2.0]):
            pred = fit_grnn(X[tr], y[tr], sig).predict(X[~tr])
            assert res.rmse[s, r] == pytest.approx(np.sqrt(np.mean((pred - y[~tr]) ** 2)), rel=1e-10)


def test_rrsv_result_statistics_and_best_spread():
    ds = synthetic_dataset(np.random.default_rng(0), n_features_=12)
    res = spread_search(ds.X, ds.y, np.random.default_rng(1), n_repeats=40)
    np.testing.assert_allclose(res.spreads, np.arange(1, 26) * 0.2)
    assert res.rmse.shape == (25, 40)
    assert np.all(res.min <= res.q25) and np.all(res.q25 <= res.median)
    assert np.all(res.median <= res.q75) and np.all(res.q75 <= res.max)
    assert res.best_spread == res.spreads[np.argmin(np.median(res.rmse, axis=1))]


def test_rrsv_masks_ratio_seed_and_groups():
    m = rrsv_masks(1350, 50, np.random.default_rng(5))
    assert m.shape == (50, 1350) and np.all(m.sum(1) == 1012)  # 3 : 1
    np.testing.assert_array_equal(m, rrsv_masks(1350, 50, np.random.default_rng(5)))
    assert not np.array_equal(m, rrsv_masks(1350, 50, np.random.default_rng(6)))
    groups = np.repeat(np.arange(135), 10)  # sets of 10 poses
    mg = rrsv_masks(1350, 50, np.random.default_rng(5), groups=groups)
    per_group = mg.reshape(50, 135, 10)
    assert np.all(per_group.all(-1) | ~per_group.any(-1))  # no set split between train and test
    assert np.all(per_group.all(-1).sum(1) == round(0.75 * 135))


def test_group_splits_never_leak():
    rng = np.random.default_rng(1)
    g = rng.choice(["down", "fwd5", "fwd10", "fwd15", "left", "right"], size=300)
    folds = group_splits(g)
    assert [f[0] for f in folds] == sorted(set(g))
    for lab, tr, te in folds:
        assert lab not in set(g[tr]) and set(g[te]) == {lab}
        assert len(np.intersect1d(tr, te)) == 0 and len(tr) + len(te) == 300


def test_holdout_predictions_use_training_folds_only():
    ds = synthetic_dataset(np.random.default_rng(2), n_features_=9)
    res = leave_one_trajectory_out(ds.X, ds.y, ds.trajectory, 1.0)
    for lab, tr, te in group_splits(ds.trajectory):
        ref = fit_grnn(ds.X[tr], ds.y[tr], 1.0).predict(ds.X[te])  # z-score from the fold's training set
        np.testing.assert_allclose(res.predictions[te], ref, rtol=1e-12)
    # the held-out modulus's labels cannot influence its own predictions
    y2 = ds.y.copy()
    held = ds.modulus == ds.modulus.max()
    y2[held] = 1e3
    a = leave_one_modulus_out(ds.X, ds.y, ds.modulus, 1.0)
    b = leave_one_modulus_out(ds.X, y2, ds.modulus, 1.0)
    np.testing.assert_array_equal(a.predictions[held], b.predictions[held])
    assert list(a.labels) == sorted(set(ds.modulus.tolist()))


def test_per_modulus_rrsv_sees_only_its_modulus():
    ds = synthetic_dataset(np.random.default_rng(4), n_features_=9)
    y2 = ds.y.copy()
    soft = ds.modulus == ds.modulus.min()
    y2[~soft] = 1e3  # garbage labels in the other moduli
    a = rrsv_per_modulus(ds.X, ds.y, ds.modulus, 1.0, np.random.default_rng(9), n_repeats=30)
    b = rrsv_per_modulus(ds.X, y2, ds.modulus, 1.0, np.random.default_rng(9), n_repeats=30)
    key = ds.modulus.min().item()
    np.testing.assert_array_equal(a[key], b[key])  # first modulus: same splits in both runs
    assert set(a) == set(np.unique(ds.modulus).tolist())


def test_invalid_inputs_raise_config_error():
    X, y = np.zeros((10, 2)), np.zeros(10)
    with pytest.raises(ConfigError, match="spread"):
        fit_grnn(X, y, 0.0)
    with pytest.raises(ConfigError, match="rng"):
        rrsv(X, y, 1.0, rng=42)
    with pytest.raises(ConfigError, match="y"):
        fit_grnn(X, np.zeros(9), 1.0)
    with pytest.raises(ConfigError, match="normalisation"):
        spread_search(X, y, np.random.default_rng(0), normalisation="batch")
    with pytest.raises(ConfigError, match="groups"):
        leave_one_group_out(X, y, np.zeros(10), 1.0)
    assert len(SPREADS) == 25 and SPREADS[0] == 0.2 and SPREADS[-1] == 5.0


def test_bench_grnn_json(tmp_path, capsys):
    from palpsim.cli import main

    ds = synthetic_dataset(np.random.default_rng(0), n_features_=6)
    path = tmp_path / "features.npz"
    np.savez(path, X=ds.X, y=ds.y, modulus=ds.modulus, trajectory=ds.trajectory)
    assert main(["bench", "grnn", "--json", "--data", str(tmp_path), "--repeats", "10"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["n_samples"], out["n_features"]) == (1350, 6) and out["seconds"] > 0
    assert main(["bench", "grnn", "--data", str(tmp_path / "missing.npz")]) == 2


def test_boundary_bias_at_zero_and_zero_force_samples():
    """A GRNN is a weighted mean of its targets, so at the edge of the data (an undeformed
    surface: zero force, the smallest label) it is biased toward the interior; samples at
    the boundary itself (the zero-force samples at P0) remove the bias. y = x on
    x = 0.1 ... 1 (the paper's 10 poses), spread 0.2 in z units (0.058 in x: below the pose
    spacing, as the fix needs; with a spread wider than the spacing the zero samples only
    dilute the bias)."""
    rng = np.random.default_rng(3)
    x = np.repeat(np.arange(1, 11) * 0.1, 10)[:, None] + rng.normal(0, 0.005, (100, 1))
    y = x[:, 0].copy()
    q = rng.normal(0, 0.005, (50, 1))  # undeformed: features ~ 0 (noise)
    biased = fit_grnn(x, y, 0.2).predict(q).mean()
    assert biased > 0.09  # pulled up to the first pose and beyond
    x0 = np.vstack([x, rng.normal(0, 0.005, (10, 1))])
    y0 = np.concatenate([y, np.zeros(10)])
    fixed = fit_grnn(x0, y0, 0.2).predict(q).mean()
    assert abs(fixed) < 0.03
