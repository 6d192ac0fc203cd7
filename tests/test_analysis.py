"""Seed 001 analysis: AR fits, AIC/Wilcoxon order selection, NRMSE, ellipse, frequency, IO."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.analysis import (
    PAPER_REACTIVE_AR2,
    ROBOT_LOOP_S,
    aic,
    dominant_frequency,
    fit_ar,
    fit_ellipse,
    force_correlations,
    k_step_prediction,
    load_ft_csv,
    moving_average_gain,
    nrmse_fit,
    sample_at_ar_rate,
    select_order,
    simulate_ar,
    synthetic_demonstration,
)
from palpsim.analysis.io import save_ft_csv
from palpsim.errors import ConfigError
from palpsim.sensors.ft import moving_average

AR3 = (1.0, -1.2, 0.6, -0.3)  # stable: poles 0.72 and 0.24 ± 0.59j


def _se_tol(a, n):
    # 4 σ of the LS AR(2) estimate, σ ≈ sqrt((1 - φ2²)/n)
    return 4.0 * np.sqrt((1.0 - a[2] ** 2) / n)


@pytest.mark.parametrize("kind", ["reactive", "predictive"])
def test_fit_ar_recovers_paper_ar2(kind):
    x = simulate_ar(PAPER_REACTIVE_AR2, 20000, np.random.default_rng(1), sigma=0.05) + 3.2
    f = fit_ar(x, 2, kind)
    # stationary process: backward (predictive) LS converges to the same polynomial
    np.testing.assert_allclose(f.a, PAPER_REACTIVE_AR2, atol=_se_tol(PAPER_REACTIVE_AR2, 20000))
    assert f.a[0] == 1.0 and f.mean == pytest.approx(3.2, abs=0.1)
    assert f.sigma2 == pytest.approx(0.05**2, rel=0.05)


def test_fit_ar_recovers_ar3():
    f = fit_ar(simulate_ar(AR3, 20000, np.random.default_rng(2)), 3)
    np.testing.assert_allclose(f.a, AR3, atol=0.03)


def test_generator_at_paper_rate_recovers_coefficients():
    d = synthetic_demonstration(np.random.default_rng(3), duration_s=20.0)
    assert d["params"]["hold_samples"] == 1 and len(d["normal_ar"]) == 20000
    f = fit_ar(d["Fz_true"], 2)
    np.testing.assert_allclose(f.a, PAPER_REACTIVE_AR2, atol=_se_tol(PAPER_REACTIVE_AR2, 20000))
    assert np.mean(d["Fz"]) == pytest.approx(3.2, abs=0.15)
    assert np.std(d["normal_ar"]) == pytest.approx(0.5)


def test_generator_at_robot_cycle_recovers_from_recorded_force():
    ar_rate = 1.0 / ROBOT_LOOP_S
    # noise-free: block centres of the span-21 centred average equal the held AR values
    clean = synthetic_demonstration(np.random.default_rng(4), 60.0, ar_rate_hz=ar_rate, sensor=None)
    z = sample_at_ar_rate(clean["Fz"], 1000.0, ar_rate)
    np.testing.assert_allclose(z - 3.2, clean["normal_ar"], atol=1e-12)
    # Mini40 noise + MA 21: coefficients within 0.05 (errors-in-variables bias ≈ 0.02)
    d = synthetic_demonstration(np.random.default_rng(5), 1200.0, ar_rate_hz=ar_rate)
    f = fit_ar(sample_at_ar_rate(d["Fz"], 1000.0, ar_rate), 2)
    assert f.n == 10000 - 2
    np.testing.assert_allclose(f.a, PAPER_REACTIVE_AR2, atol=0.05)


def test_generator_is_deterministic():
    a = synthetic_demonstration(np.random.default_rng(9), 2.0)
    b = synthetic_demonstration(np.random.default_rng(9), 2.0)
    for k in ("Fx", "Fy", "Fz", "normal_ar"):
        np.testing.assert_array_equal(a[k], b[k])


def test_aic_definitions():
    f = fit_ar(simulate_ar(PAPER_REACTIVE_AR2, 2000, np.random.default_rng(6)), 2)
    assert aic(f) == pytest.approx(np.log(f.sigma2) + 4.0 / f.n)
    assert aic(f, normalised=False) == pytest.approx(f.n * aic(f) + f.n * (np.log(2 * np.pi) + 1))


@pytest.mark.parametrize("a, order", [((1.0, -0.8), 1), (PAPER_REACTIVE_AR2, 2), (AR3, 3)])
def test_select_order_picks_true_order(a, order):
    rng = np.random.default_rng(10 + order)
    trials = [simulate_ar(a, 3000, rng) for _ in range(12)]
    sel = select_order(trials)
    assert sel.selected == order
    assert sel.aic.shape == (12, 6) and sel.p_values.shape == (5,)
    if order > 1:
        assert sel.p_values[order - 2] < 1e-3  # (order-1) vs order: large AIC drop
    assert sel.p_values[order - 1] > 0.05  # order vs order+1: no information gain
    assert np.median(sel.best_per_trial) == order
    assert select_order(trials, test="signedrank").selected == order


def test_k_step_prediction_exact_on_noise_free_ar():
    a = np.array(PAPER_REACTIVE_AR2)
    x = np.zeros(400)
    x[:2] = [1.0, 0.7]
    for t in range(2, 400):
        x[t] = -a[1] * x[t - 1] - a[2] * x[t - 2]
    for k in (1, 5, 25):
        idx, p = k_step_prediction(x, a, k)
        np.testing.assert_allclose(p, x[idx], atol=1e-12)
        idx, p = k_step_prediction(x[::-1].copy(), a, k, kind="predictive")
        np.testing.assert_allclose(p, x[::-1][idx], atol=1e-12)
    fits = nrmse_fit(x, fit_ar(x, 2, demean=False))
    np.testing.assert_allclose(fits, 100.0, atol=1e-6)


def test_nrmse_fit_ar1_analytic():
    phi = 0.95
    x = simulate_ar((1.0, -phi), 200000, np.random.default_rng(7))
    f = fit_ar(x, 1)
    hs = (0.005, 0.010, 0.025)
    got = nrmse_fit(x, f, rate_hz=1000.0, horizons_s=hs, normalisation="std")
    k = np.array([5, 10, 25])
    expected = 100.0 * (1.0 - np.sqrt(1.0 - phi ** (2 * k)))  # k-step error var γ0 (1 - φ^2k)
    np.testing.assert_allclose(got, expected, atol=1.5)
    rng_fit = nrmse_fit(x, f, rate_hz=1000.0, horizons_s=hs)
    idx, _ = k_step_prediction(x, f.a, 5, mean=f.mean)
    ratio = np.std(x[idx]) / np.ptp(x[idx])
    assert (100 - rng_fit[0]) == pytest.approx((100 - got[0]) * ratio, rel=1e-9)


def test_fit_ellipse_exact_and_angle_wrap():
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    for ang_deg, expect in ((40.0, 40.0), (100.0, -80.0)):
        c, s = np.cos(np.deg2rad(ang_deg)), np.sin(np.deg2rad(ang_deg))
        ex, ey = 2.0 * np.cos(th), 0.7 * np.sin(th)
        e = fit_ellipse(0.3 + c * ex - s * ey, -0.2 + s * ex + c * ey)
        np.testing.assert_allclose(e.centre, [0.3, -0.2], atol=1e-9)
        assert (e.semi_major, e.semi_minor) == pytest.approx((2.0, 0.7), rel=1e-9)
        assert np.rad2deg(e.angle_rad) == pytest.approx(expect, abs=1e-7)
        assert e.area == pytest.approx(np.pi * 1.4)


def test_generator_ellipse_scaled_by_moving_average_gain():
    d = synthetic_demonstration(np.random.default_rng(8), 10.0, lateral_normal_coupling=0.0,
                                lateral_centre_N=(0.2, -0.1))
    g = moving_average_gain(22.3, 21, 1000.0)
    assert g == pytest.approx(0.6769, abs=1e-4)
    e = fit_ellipse(d["Fx"][10:-10], d["Fy"][10:-10])
    assert e.semi_major == pytest.approx(1.0 * g, rel=0.02)
    assert e.semi_minor == pytest.approx(0.5 * g, rel=0.02)
    assert np.rad2deg(e.angle_rad) == pytest.approx(-30.0, abs=1.0)
    np.testing.assert_allclose(e.centre, [0.2, -0.1], atol=0.01)


def test_moving_average_gain_matches_filtered_sine():
    t = np.arange(5000) / 1000.0
    y = moving_average(np.sin(2 * np.pi * 22.3 * t), 21, "centred")[100:-100]
    assert np.max(np.abs(y)) == pytest.approx(moving_average_gain(22.3, 21, 1000.0), rel=2e-3)


@pytest.mark.parametrize("f_lat", [22.3, 17.3])
def test_dominant_frequency_recovered(f_lat):
    d = synthetic_demonstration(np.random.default_rng(11), 10.0, f_lat_hz=f_lat)
    f = dominant_frequency(np.column_stack([d["Fx"], d["Fy"]]), 1000.0)
    assert f == pytest.approx(f_lat, abs=0.02)


def test_force_correlations_match_analytic():
    A, B, ang = 1.0, 0.5, np.deg2rad(-30.0)
    c, s = np.cos(ang), np.sin(ang)
    vx, vy, cxy = A**2 * c**2 + B**2 * s**2, A**2 * s**2 + B**2 * c**2, (A**2 - B**2) * s * c
    r_xy = cxy / np.sqrt(vx * vy)  # uniform phase on the ellipse
    ph = np.linspace(0, 2 * np.pi, 100000, endpoint=False)
    rho = np.hypot(A * np.cos(ph), B * np.sin(ph))
    kappa = -0.115
    r_ln = kappa * rho.mean() / np.sqrt((1 + kappa**2) * np.mean(rho**2) - rho.mean() ** 2)
    assert r_ln == pytest.approx(-0.45, abs=0.005)
    d = synthetic_demonstration(np.random.default_rng(12), 60.0)
    got = force_correlations(d["Fx_true"], d["Fy_true"], d["Fz_true"])
    assert got["r_fx_fy"] == pytest.approx(r_xy, abs=0.01)
    assert got["r_lateral_normal"] == pytest.approx(r_ln, abs=0.06)
    rec = force_correlations(d["Fx"], d["Fy"], d["Fz"])
    assert rec["r_fx_fy"] == pytest.approx(r_xy, abs=0.02) and rec["p_fx_fy"] < 1e-6
    d0 = synthetic_demonstration(np.random.default_rng(12), 60.0, lateral_normal_coupling=0.0)
    assert abs(force_correlations(d0["Fx_true"], d0["Fy_true"], d0["Fz_true"])["r_lateral_normal"]) < 0.05


def test_csv_roundtrip_and_units(tmp_path):
    t = np.arange(5) / 1000.0
    F = np.arange(15.0).reshape(5, 3)
    T = -np.arange(15.0).reshape(5, 3) * 1e-3
    p = tmp_path / "a.csv"
    save_ft_csv(p, t, F, T)
    r = load_ft_csv(p)
    np.testing.assert_allclose(r.t, t)
    np.testing.assert_allclose(r.force, F)
    np.testing.assert_allclose(r.torque, T)
    assert r.rate_hz == pytest.approx(1000.0) and r.uniform
    q = tmp_path / "b.csv"
    q.write_text("# lab export\ntime (ms),Fx [mN],Fy,Fz [mN],extra\n0,1000,2,3000,x\n2,0,0,0,y\n")
    r = load_ft_csv(q)
    np.testing.assert_allclose(r.t, [0.0, 0.002])
    np.testing.assert_allclose(r.force[0], [1.0, 2.0, 3.0])
    assert r.torque is None and r.rate_hz == pytest.approx(500.0)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("t,Fx,Fy\n0,1,2\n1,1,2\n", "'Fz'"),
        ("t,Fx,Fy,Fz,Tx,Ty\n0,1,2,3,4,5\n1,1,2,3,4,5\n", "'Tz'"),
        ("t,Fx,Fy,Fz\n0,1,2,3\n1,1,abc,3\n", "row 2, column 'fy'"),
        ("t,Fx,Fy,Fz\n0,1,2,3\n0,1,2,3\n", "'t'"),
        ("t [h],Fx,Fy,Fz\n0,1,2,3\n1,1,2,3\n", "unit"),
    ],
)
def test_csv_errors_name_the_problem(tmp_path, text, needle):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_ft_csv(p)
    assert needle in ei.value.field


def test_invalid_inputs_raise_config_error():
    with pytest.raises(ConfigError) as ei:
        fit_ar(np.ones(100), 2, kind="forward")
    assert ei.value.field == "kind" and "predictive" in ei.value.allowed
    with pytest.raises(ConfigError):
        synthetic_demonstration(np.random.default_rng(0), 10.0, ar_rate_hz=300.0)
    with pytest.raises(ConfigError):
        select_order([np.ones(50)] * 2)
    with pytest.raises(ConfigError):
        simulate_ar((1.0, -1.98, 0.819, -0.164), 10, np.random.default_rng(0))  # paper AR(3): root 1.51
