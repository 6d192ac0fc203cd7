"""One random stream per trial component (issue 15): palpsim.rngs.spawn_streams and the
trial kinds that use it. A component that draws more must not move another's stream."""

from __future__ import annotations

import numpy as np
import pytest

from palpsim.errors import ConfigError
from palpsim.rngs import spawn_streams


def test_same_seed_same_streams_and_order_is_the_names():
    a = spawn_streams(np.random.default_rng(7), ("x", "y", "z"))
    b = spawn_streams(np.random.default_rng(7), ("x", "y", "z"))
    assert list(a) == ["x", "y", "z"]
    for k in a:
        np.testing.assert_array_equal(a[k].standard_normal(5), b[k].standard_normal(5))
    # the order of the names is the spawn order: child i of the parent
    kids = np.random.default_rng(7).spawn(3)
    c = spawn_streams(np.random.default_rng(7), ("x", "y", "z"))
    for k, kid in zip(("x", "y", "z"), kids):
        np.testing.assert_array_equal(c[k].random(4), kid.random(4))
    # another seed: other numbers
    d = spawn_streams(np.random.default_rng(8), ("x", "y", "z"))
    assert not np.array_equal(d["x"].random(4), spawn_streams(np.random.default_rng(7), ("x",))["x"].random(4))


def test_a_component_drawing_more_leaves_the_others_alone():
    a = spawn_streams(np.random.default_rng(3), ("ft", "oct", "start"))
    b = spawn_streams(np.random.default_rng(3), ("ft", "oct", "start"))
    b["ft"].standard_normal(1000)  # one component draws more
    for k in ("oct", "start"):
        np.testing.assert_array_equal(a[k].random(8), b[k].random(8))
    assert not np.array_equal(a["ft"].random(8), b["ft"].random(8))


def test_bad_input_is_named():
    with pytest.raises(ConfigError, match="rng"):
        spawn_streams(0, ("a",))
    with pytest.raises(ConfigError, match="streams"):
        spawn_streams(np.random.default_rng(0), ("a", "a"))
    with pytest.raises(ConfigError, match="streams"):
        spawn_streams(np.random.default_rng(0), ())


def test_trial_kinds_name_their_streams():
    from palpsim.experiments.closed_loop import trial as cl
    from palpsim.experiments.konstantinova2017 import trial as k17
    from palpsim.experiments.oct_palpation import trial as op
    from palpsim.experiments.otte2016 import trial as o16

    assert k17.RNG_STREAMS == ("nano17", "controller")
    assert o16.RNG_STREAMS == ("trajectory", "nano43", "oct", "p0_offset")
    assert cl.RNG_STREAMS == ("spread_search", "nano43", "oct", "start")
    assert op.TRAINING_RNG_STREAMS == ("oct", "nano17", "controller")
    assert op.PALPATION_RNG_STREAMS == ("spread_search", "nano17", "oct", "controller")


def test_otte2016_nano43_drawing_more_leaves_trajectory_p0_and_oct_unchanged(tmp_path, monkeypatch):
    """Two seed 000 trials with the same seed whose only difference is extra draws from the
    Nano43's stream: the start location, the P0 placement error, the OCT volumes (features)
    and the physics are the same numbers; only the Nano43 labels move. (With one shared
    generator, as before issue 15, the extra draws shifted the OCT speckle and noise.)"""
    from palpsim.campaign.trials import TrialContext
    from palpsim.experiments.otte2016 import trial as o16

    p = o16.OtteParams(E_kpa=38.0, trajectory="downwards", n_poses=1, oct="fast64", mesh_size_mm=1.5,
                       p0_error_mm=0.1, zero_sample=False)

    def run():
        return o16.run_otte2016(p, np.random.default_rng(11), TrialContext("t0", 0, 1, 0, None, None, tmp_path))

    base = run()
    real = o16.spawn_streams

    def more_nano43(rng, names):
        s = real(rng, names)
        s["nano43"].standard_normal(12345)  # the F/T component draws more than before
        return s

    monkeypatch.setattr(o16, "spawn_streams", more_nano43)
    other = run()
    for k in ("start_x", "start_y", "p0_offset", "lift"):
        assert base.attrs[k] == other.attrs[k], k
    assert base.attrs["p0_offset"] != 0.0
    for k in ("features/A", "features/B", "features/C", "ground_truth/force", "poses/tip/position"):
        np.testing.assert_array_equal(base.arrays[k].data, other.arrays[k].data, err_msg=k)
    assert not np.array_equal(base.arrays["ft/nano43/force"].data, other.arrays["ft/nano43/force"].data)


def test_seed001_trial_draws_the_nano17_noise_from_its_own_stream(monkeypatch):
    """The seed 001 trial builds its Nano17 on child "nano17" of the trial generator and hands
    the controller child "controller" (not the trial generator itself)."""
    from palpsim.experiments.konstantinova2017 import trial as k17

    seen = {}

    def spy_rig_sensors(p, rng):
        seen["ft"] = rng
        raise RuntimeError("stop")  # only the wiring is under test here

    monkeypatch.setattr(k17, "rig_sensors", spy_rig_sensors)
    monkeypatch.setattr(k17, "build_location", lambda p: (None, (0.0, 0.0)))
    trial_rng = np.random.default_rng(5)
    with pytest.raises(RuntimeError, match="stop"):
        k17.run_konstantinova2017(k17.KonstantinovaParams(location="d9"), trial_rng, None)
    expect = spawn_streams(np.random.default_rng(5), k17.RNG_STREAMS)["nano17"]
    assert seen["ft"] is not trial_rng
    np.testing.assert_array_equal(seen["ft"].standard_normal(6), expect.standard_normal(6))


def test_ft_and_oct_are_sensors_that_reset_onto_a_new_stream():
    """FTSensor and OCTScanner are palpsim.sensors.Sensor components: reset(rng) puts each on
    that stream, giving the numbers of a new sensor built on it."""
    from palpsim.sensors import Sensor
    from palpsim.sensors.ft import FTSensor
    from palpsim.sensors.oct import OCTConfig, OCTScanner, TissueInput, plane_mesh, pose_matrix

    ft = FTSensor("nano43", 1000.0, rng=np.random.default_rng(0))
    ft.sample(0.0, np.ones(6))
    ft.reset(np.random.default_rng(9))
    fresh = FTSensor("nano43", 1000.0, rng=np.random.default_rng(9))
    for k in range(5):
        a, b = ft.sample(k * 1e-3, np.ones(6)), fresh.sample(k * 1e-3, np.ones(6))
        np.testing.assert_array_equal(a[0].force, b[0].force)
    with pytest.raises(ConfigError, match="ft.rng"):
        ft.reset(3)

    top = 0.7e-3  # scan top plane above the flat surface [m] (as tests/test_oct.py)
    c = OCTConfig.fast64()
    cfg = c.with_(n_x=16, n_y=16, focus_depth_um=(top + 0.2e-3) / c.axial_scale_index * 1e6)
    v, t = plane_mesh(0.004, 32)
    pose = pose_matrix((0.0, 0.0, top))
    sc = OCTScanner(cfg, np.random.default_rng(1))
    sc.scan(TissueInput(v, t), scan_pose=pose)
    sc.reset(np.random.default_rng(2))
    assert sc.n_scans == 0
    a = sc.scan(TissueInput(v, t), scan_pose=pose).data
    b = OCTScanner(cfg, np.random.default_rng(2)).scan(TissueInput(v, t), scan_pose=pose).data
    np.testing.assert_array_equal(a, b)
    other = OCTScanner(cfg, np.random.default_rng(1)).scan(TissueInput(v, t), scan_pose=pose).data
    assert not np.array_equal(a, other)  # the stream is what sets the speckle and noise
    with pytest.raises(ConfigError, match="oct.rng"):
        sc.reset(True)
    assert isinstance(ft, Sensor) and isinstance(sc, Sensor)


def test_estimator_streams_spread_search_draws_from_its_own_stream():
    """experiments.common.estimator_streams (closed_loop_indentation, oct_ar_palpation): the
    trial's streams, and with spread 0 the RRSV best spread on child "spread_search" (the
    same number as spread_search on that child); a given spread is returned as given; too
    few samples or no "spread_search" stream are named errors."""
    from palpsim.estimation import spread_search
    from palpsim.experiments.common import SPREAD_SEARCH_REPEATS, estimator_streams

    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 3))
    y = X[:, 0] + 0.1 * rng.normal(size=40)
    names = ("spread_search", "nano43", "oct")
    streams, s = estimator_streams(np.random.default_rng(9), names, 0.0, X, y, "train.json")
    ref = spawn_streams(np.random.default_rng(9), names)
    assert s == float(spread_search(X, y, ref["spread_search"], n_repeats=SPREAD_SEARCH_REPEATS).best_spread)
    assert s > 0 and list(streams) == list(names)
    np.testing.assert_array_equal(streams["oct"].random(4), ref["oct"].random(4))
    assert estimator_streams(np.random.default_rng(9), names, 0.7, X, y, "train.json")[1] == 0.7
    with pytest.raises(ConfigError, match="training.*>= 4"):
        estimator_streams(np.random.default_rng(9), names, 0.0, X[:3], y[:3], "train.json")
    with pytest.raises(ConfigError, match="spread_search"):
        estimator_streams(np.random.default_rng(9), ("nano43",), 0.0, X, y, "train.json")


def test_window_steps_and_shifted_pose():
    from palpsim.experiments.common import window_steps
    from palpsim.robots.hexapod import HexapodPose

    assert window_steps(20e-3, 1e-3) == 20 and window_steps(1e-5, 1e-3) == 1 and window_steps(2.6e-3, 1e-3) == 3
    p = HexapodPose(1e-3, 2e-3, 3e-3, 0.1, 0.2, 0.3)
    assert p.shifted(-1e-3) == HexapodPose(1e-3, 2e-3, 3e-3 - 1e-3, 0.1, 0.2, 0.3)
