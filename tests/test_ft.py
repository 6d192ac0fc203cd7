"""ATI F/T sensor model: calibrations, noise, quantisation, saturation, timing, filter, frames."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.sensors.ft import (
    CALIBRATIONS,
    MODEL_ALIASES,
    FTSensor,
    ToolTransform,
    get_calibration,
    moving_average,
    mujoco_to_ati,
    quantise,
    sensing_to_mounting_face,
    transform_wrench,
)

G = 9.81  # [m/s²], matches the MuJoCo model below


def _noiseless(model: str = "nano17", **kw) -> FTSensor:
    return FTSensor(model, rng=np.random.default_rng(0), noise_sigma=np.zeros(6), **kw)


def test_calibration_table_matches_specs():
    assert set(CALIBRATIONS) == {
        "nano17_si_12_0.12", "nano17_si_25_0.25", "nano43_si_18_0.25",
        "nano43_si_36_0.5", "mini40_si_40_2", "mini40_si_80_4",
    }
    m40 = get_calibration("mini40")
    np.testing.assert_allclose(m40.range, [40, 40, 120, 2, 2, 2])
    np.testing.assert_allclose(m40.resolution, [0.01, 0.01, 0.02, 2.5e-4, 2.5e-4, 2.5e-4])
    n17 = get_calibration("nano17")
    np.testing.assert_allclose(n17.range, [12, 12, 17, 0.12, 0.12, 0.12])
    np.testing.assert_allclose(n17.resolution[:3], 1 / 320)
    np.testing.assert_allclose(n17.resolution[3:], 1 / 64e3)
    assert get_calibration("nano43").dz_m == pytest.approx(4.3434e-3)
    assert get_calibration("nano17").dz_m == pytest.approx(6.096e-3)
    assert get_calibration("mini40_si_80_4").dz_m == pytest.approx(5.3594e-3)
    assert get_calibration("nano43_si_36_0.5").resolution_status == "assumed"
    for alias, key in MODEL_ALIASES.items():
        assert get_calibration(alias) is CALIBRATIONS[key]


def test_unknown_model_lists_valid_names():
    with pytest.raises(ConfigError) as ei:
        get_calibration("nano18")
    assert ei.value.field == "ft.model" and "mini40_si_40_2" in ei.value.allowed and "nano17" in ei.value.allowed


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"rate_hz": 7001.0}, "ft.rate_hz"),
        ({"rate_hz": 0.0}, "ft.rate_hz"),
        ({"filter_span": 0}, "ft.filter_span"),
        ({"noise_scale": -1.0}, "ft.noise_scale"),
        ({"bias": [0, 0, 0]}, "ft.bias"),
    ],
)
def test_invalid_config_names_field(kw, field):
    with pytest.raises(ConfigError) as ei:
        FTSensor("mini40", rng=np.random.default_rng(0), **kw)
    assert ei.value.field == field


def test_rate_7khz_allowed():
    assert FTSensor("mini40", rate_hz=7000.0, rng=np.random.default_rng(0)).rate_hz == 7000.0


def test_quantise_step_is_resolution():
    res = np.array([0.1, 0.25])
    x = np.array([[0.149, 0.376], [-0.151, -0.1]])
    np.testing.assert_allclose(quantise(x, res), [[0.1, 0.5], [-0.2, -0.0]])
    # through the sensor: a fine ramp on Fz comes out in steps of exactly 1/320 N
    s = _noiseless("nano17")
    out = [s.sample(k / 1000, [0, 0, k * 1e-4, 0, 0, 0])[0].force[2] for k in range(400)]
    counts = np.asarray(out) * 320
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    steps = np.unique(np.round(np.diff(counts)))
    assert set(steps) == {0.0, 1.0}


def test_noise_sigma_matches_scale_plus_quantisation():
    # σ² of the reading = (1.5 res)² + res²/12 (Sheppard); 20000 samples: σ̂ within 2 %.
    s = FTSensor("mini40", rng=np.random.default_rng(7))
    x = np.array([s.sample(k / 1000, np.zeros(6))[0].wrench for k in range(20000)])
    res = get_calibration("mini40").resolution
    expected = res * np.sqrt(1.5**2 + 1 / 12)
    np.testing.assert_allclose(x.std(axis=0), expected, rtol=0.02)
    assert np.all(np.abs(x.mean(axis=0)) < 4 * expected / np.sqrt(20000))


def test_same_seed_same_noise_other_seed_differs():
    def run(seed):
        s = FTSensor("nano43", rng=np.random.default_rng(seed))
        return np.array([s.sample(k / 1000, [0.1, 0, -2, 0, 0, 0])[0].wrench for k in range(200)])

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_saturation_flagged_and_reported_at_rail():
    s = _noiseless("nano17")  # Fz range 17 N, Tx 0.12 N·m
    ok = s.sample(0.0, [0, 0, 16.9, 0, 0, 0])[0]
    assert not ok.any_saturated
    hi = s.sample(0.001, [0, 0, 25.0, 0, 0, 0])[0]
    np.testing.assert_array_equal(hi.saturated, [False, False, True, False, False, False])
    assert hi.force[2] == pytest.approx(17.0)
    lo = s.sample(0.002, [-13.0, 0, 0, 0.2, 0, 0])[0]
    np.testing.assert_array_equal(lo.saturated, [True, False, False, True, False, False])
    assert lo.force[0] == pytest.approx(-12.0) and lo.torque[0] == pytest.approx(0.12)
    assert s.n_saturated == 2


@pytest.mark.parametrize("physics_hz", [1000, 2000])
def test_timestamps_exact_at_1khz(physics_hz):
    s = _noiseless("mini40", rate_hz=1000.0)
    t, dt, got = 0.0, 1.0 / physics_hz, []
    for i in range(physics_hz):  # 1 s, time accumulated like mj_step
        got += s.sample(t, [0, 0, 0.02 * i, 0, 0, 0])  # 0.02 N = one Fz count
        t += dt
    assert [x.k for x in got] == list(range(1000))
    assert [x.t for x in got] == [k / 1000 for k in range(1000)]
    ratio = physics_hz // 1000
    # each sample carries the wrench of the physics step at its grid time
    np.testing.assert_allclose([x.force[2] for x in got], 0.02 * ratio * np.arange(1000), rtol=1e-12)


def test_sensor_faster_than_physics_holds_wrench():
    s = _noiseless("mini40", rate_hz=2000.0)
    a = s.sample(0.0, [0, 0, 1.0, 0, 0, 0])
    b = s.sample(0.001, [0, 0, 2.0, 0, 0, 0])
    assert [x.t for x in a + b] == [0.0, 0.0005, 0.001]
    np.testing.assert_allclose([x.force[2] for x in a + b], [1.0, 1.0, 2.0])
    assert s.latest is b[-1]


def test_moving_average_group_delay_and_centred_edges():
    n = np.arange(100.0)
    y = moving_average(n, 21, "causal")
    np.testing.assert_allclose(y[20:], n[20:] - 10.0)  # (span-1)/2 samples
    np.testing.assert_allclose(y[:3], [0.0, 0.5, 1.0])
    yc = moving_average(n, 21, "centred")
    np.testing.assert_allclose(yc, n)  # zero phase on a ramp, shrinking ends included
    x = np.random.default_rng(0).standard_normal(50)
    assert moving_average(x, 5, "centred")[2] == pytest.approx(x[:5].mean())
    assert moving_average(x, 5, "centred")[0] == x[0]


def test_sensor_filter_delays_ramp_by_10ms():
    s = _noiseless("nano17", filter_span=21)
    slope = 5.0  # [N/s]
    z = np.array([s.sample(k / 1000, [0, 0, slope * k / 1000, 0, 0, 0])[0].force[2] for k in range(300)])
    tk = np.arange(300) / 1000
    # mean of 21 quantisation errors is within res/2 of the ideal delayed ramp
    np.testing.assert_allclose(z[20:], slope * (tk[20:] - 0.010), atol=0.5 / 320)


def test_sensor_filter_is_the_causal_moving_average_of_its_readings():
    # same seed, same draws: the filtered sensor's output is moving_average(causal) of the
    # unfiltered sensor's readings, across several window wraps and a re-tare
    w = lambda k: [0.3 * np.sin(k / 7), -0.2, 1.0 + 0.01 * k, 1e-3, 0, -2e-3]  # noqa: E731
    raw = FTSensor("nano17", rng=np.random.default_rng(5))
    filt = FTSensor("nano17", rng=np.random.default_rng(5), filter_span=21)
    a = np.array([raw.sample(k / 1000, w(k))[0].wrench for k in range(130)])
    b = np.array([filt.sample(k / 1000, w(k))[0].wrench for k in range(130)])
    np.testing.assert_allclose(b, moving_average(a, 21, "causal"), rtol=0, atol=1e-12)
    raw.tare(10)
    filt.tare(10)
    a = np.array([raw.sample(k / 1000, w(k))[0].wrench for k in range(130, 200)])
    b = np.array([filt.sample(k / 1000, w(k))[0].wrench for k in range(130, 200)])
    np.testing.assert_allclose(b, moving_average(a, 21, "causal"), rtol=0, atol=1e-12)


def test_transform_wrench_known_values():
    Rz90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    F, T = transform_wrench([1.0, 2.0, -10.0], [0.05, 0, 0], Rz90, [0, 0, 0.02])
    np.testing.assert_allclose(F, [2.0, -1.0, -10.0])
    np.testing.assert_allclose(T, [-0.02, -0.09, 0.0], atol=1e-15)
    # a force applied at the tool point has no torque about the tool point
    p, f = np.array([0.03, -0.01, 0.05]), np.array([0.4, -1.0, 3.0])
    _, T2 = transform_wrench(f, np.cross(p, f), np.eye(3), p)
    np.testing.assert_allclose(T2, 0.0, atol=1e-15)
    # mounting face: a lateral force Dz above the face gives torque Dz·Fx about +y
    dz = get_calibration("nano17").dz_m
    _, T3 = sensing_to_mounting_face([1.0, 0, 0], [0, 0, 0], dz)
    np.testing.assert_allclose(T3, [0.0, dz, 0.0])


def test_sensor_tool_transform_and_tare():
    tool = ToolTransform(translation=np.array([0.1, 0.0, 0.0]))
    s = FTSensor("mini40", rng=np.random.default_rng(0), noise_sigma=np.zeros(6),
                 tool_transform=tool, bias=[0.5, 0, -1.0, 0, 0, 0])
    # Fz = -10 N applied at the tool point: 1 N·m about +y at the sensing frame
    w = [0, 0, -10.0, 0, 1.0, 0]
    x = s.sample(0.0, w)[0]
    np.testing.assert_allclose(x.force, [0.5, 0, -11.0])
    # the load has no torque about the tool point; the bias Fz (-1 N) at r leaves -r×b
    np.testing.assert_allclose(x.torque, [0, -0.1, 0], atol=1e-12)
    s.tare()
    y = s.sample(0.001, w)[0]
    np.testing.assert_allclose(y.wrench, 0.0, atol=1e-12)
    with pytest.raises(ConfigError):
        s.tare(5)
    with pytest.raises(ConfigError):
        ToolTransform(rotation=np.diag([1.0, 1.0, -1.0]))


def test_mujoco_force_sensor_sign_convention():
    mujoco = pytest.importorskip("mujoco")
    xml = """<mujoco><option gravity="0 0 -9.81"/><worldbody>
      <body name="mount"><body name="tool" pos="0 0 0.01"><site name="s"/>
        <geom type="box" size="0.01 0.01 0.01" mass="2" pos="0.05 0 0"/></body></body>
      </worldbody><sensor><force site="s"/><torque site="s"/></sensor></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    F, T = mujoco_to_ati(d.sensordata[:3], d.sensordata[3:], site_on="tool_side")
    load = np.array([0, 0, -2.0 * G])  # the 2 kg payload pushes down on the tool side
    np.testing.assert_allclose(F, load, atol=1e-9)
    np.testing.assert_allclose(T, np.cross([0.05, 0, 0], load), atol=1e-9)
    F2, _ = mujoco_to_ati(d.sensordata[:3], d.sensordata[3:], site_on="mounting_side")
    np.testing.assert_allclose(F2, -load, atol=1e-9)


def test_mujoco_to_ati_wrench_is_mujoco_to_ati_on_six_entries():
    import pytest

    from palpsim.errors import ConfigError
    from palpsim.sensors.ft import mujoco_to_ati, mujoco_to_ati_wrench

    w = np.array([0.1, -0.2, 0.0, -0.0, 0.03, -1e-3])
    for side in ("tool_side", "mounting_side"):
        F, T = mujoco_to_ati(w[:3], w[3:], side)
        assert mujoco_to_ati_wrench(w, side).tobytes() == np.concatenate([F, T]).tobytes()
    assert mujoco_to_ati_wrench(w)[0] == -0.1
    with pytest.raises(ConfigError, match="site_on"):
        mujoco_to_ati_wrench(w, "flange")
