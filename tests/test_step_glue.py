"""The 1 kHz glue rewritten on Python floats gives the numpy expressions' results bit for bit."""

import math

import numpy as np

from palpsim.control.base import RunnerConfig, normal_force, rate_limit
from palpsim.sensors.ft import FTSensor


def _rate_limit_numpy(cur, target, cfg, dt):
    """rate_limit as it was written on (3,) arrays."""
    step = target - cur
    lat = math.hypot(step[0], step[1])
    lmax = cfg.max_lateral_speed * dt
    if lat > lmax:
        step[:2] *= lmax / lat
    zmax = cfg.max_normal_speed * dt
    step[2] = min(max(float(step[2]), -zmax), zmax)
    return cur + step


def test_rate_limit_bit_identical():
    g = np.random.default_rng(0)
    cfg = RunnerConfig()
    n_lat = n_z = 0
    for i in range(20000):
        cur = g.standard_normal(3) * 0.3
        tgt = cur + g.standard_normal(3) * 10 ** g.uniform(-7, -2)
        if i % 10 == 0:
            tgt[2] = cur[2]
        ref = _rate_limit_numpy(cur.copy(), tgt.copy(), cfg, 1e-3)
        got = rate_limit(cur, tgt, cfg, 1e-3)
        assert got.tobytes() == ref.tobytes()
        n_lat += math.hypot(*(tgt - cur)[:2]) > cfg.max_lateral_speed * 1e-3
        n_z += abs(tgt[2] - cur[2]) > cfg.max_normal_speed * 1e-3
    assert n_lat > 1000 and n_z > 1000  # both limits were exercised


def test_normal_force_is_minus_fz():
    s = FTSensor("nano17", rng=np.random.default_rng(1), noise_scale=0.0)
    assert normal_force(None) == 0.0
    smp = s.sample(0.0, np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0]))[0]
    assert normal_force(smp) == float(-smp.force[2]) == 0.5


def test_identity_frame_shortcuts_bit_identical():
    """ArmCore's default frame skips the matrix products where the result is provably the
    same bits: the servo's position (zeros + I @ p == p + 0.0, zero entries included) and
    the rotation product once per orientation; the frame's arrays cannot be changed in place."""
    import itertools

    from palpsim.env.arm import _FramedServo

    o, eye = np.zeros(3), np.eye(3)
    fs = _FramedServo(None, o, eye, identity=True)
    vals = [0.0, -0.0, 1.5, -1.5, 3e-300, -2e-17]
    for v in itertools.product(vals, repeat=3):
        p = np.array(v)
        assert fs._position(p).tobytes() == (o + eye @ p).tobytes()
    R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, -0.0], [0.0, 0.0, -1.0]])
    assert fs._rotation(R).tobytes() == (eye @ R).tobytes()
    assert fs._rotation(R) is fs._rotation(R.copy())  # cached per orientation
    R2 = R[[1, 0, 2]]
    assert fs._rotation(R2).tobytes() == (eye @ R2).tobytes()
    # non-finite input takes the general path (the IK then rejects it)
    p = np.array([np.inf, 0.0, 1.0])
    with np.errstate(invalid="ignore"):
        assert np.array_equal(fs._position(p), o + eye @ p, equal_nan=True)
    # a general frame multiplies
    th = 0.4
    Rf = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
    of = np.array([0.1, -0.2, 0.3])
    gs = _FramedServo(None, of, Rf)
    p = np.array([0.01, 0.0, -0.02])
    assert gs._position(p).tobytes() == (of + Rf @ p).tobytes()
    assert gs._rotation(R).tobytes() == (Rf @ R).tobytes()


def test_default_frame_is_read_only():
    from palpsim.env.arm import ArmCore

    import pytest

    from palpsim.experiments.konstantinova2017.trial import KonstantinovaParams, build_location, rig_sensors
    from palpsim.scenes.robotic_palpation import arm_kinematics

    p = KonstantinovaParams(location="d9", strategy="combined", duration_s=0.1, mesh_size_mm=1.5)
    sim, _ = build_location(p)
    ft, _ = rig_sensors(p, np.random.default_rng(0))
    core = ArmCore(sim, arm_kinematics(), ft)
    assert core._identity_frame()
    with pytest.raises(ValueError):
        core.origin[0] = 1.0
    with pytest.raises(ValueError):
        core.Rf[0, 0] = 2.0
    core.set_frame(np.zeros(3), np.eye(3))
    assert not core._identity_frame()  # any frame given to set_frame takes the general path


def test_state_ok_flags_non_finite_then_warnings():
    """Simulation.step's one compiled state check: 1 for a non-finite qpos / qvel (before any
    warning), 2 for a set warning counter, 0 otherwise (what finite_state and warning.any() said)."""
    from palpsim._coupling import finite_state, state_ok

    qpos, qvel, warn = np.zeros(7), np.zeros(6), np.zeros(8, dtype=np.int32)
    assert state_ok(qpos, qvel, warn) == 0 and finite_state(qpos, qvel)
    warn[5] = 3
    assert state_ok(qpos, qvel, warn) == 2
    for bad in (np.nan, np.inf, -np.inf):
        qv = qvel.copy()
        qv[4] = bad
        assert state_ok(qpos, qv, warn) == 1 and state_ok(qpos, qv, np.zeros(8, dtype=np.int32)) == 1
        assert not finite_state(qpos, qv)


def test_sim_step_still_raises_on_a_non_finite_state():
    """A NaN velocity raises SimulationDiverged at the step that meets it (MuJoCo resets the
    state and sets its warning, which the step names)."""
    import pytest

    from palpsim.errors import SimulationDiverged
    from palpsim.experiments.konstantinova2017.trial import KonstantinovaParams, build_location

    sim, _ = build_location(KonstantinovaParams(location="none", friction=0.0, mesh_size_mm=1.5))
    sim.step(2)
    sim.data.qvel[0] = np.nan
    with pytest.raises(SimulationDiverged, match=r"MuJoCo warnings at t = .*BADQVEL"):  # MuJoCo resets the state
        sim.step(1)


def test_ati_wrench_equals_mujoco_to_ati_wrench():
    """ArmRig.sample_ft's compiled read: -1.0 * the six (mujoco_to_ati_wrench of a tool-side
    site) bit for bit, signed zeros included, and the sum-based finite check."""
    from palpsim.sensors._ft_kernel import ati_wrench
    from palpsim.sensors.ft import mujoco_to_ati_wrench

    g = np.random.default_rng(5)
    for i in range(2000):
        sd = g.standard_normal(20) * 10.0 ** g.uniform(-8, 2)
        sd[g.integers(0, 20, 3)] = [0.0, -0.0, 1e-310][i % 3]
        a = int(g.integers(0, 14))
        out = np.empty(6)
        assert ati_wrench(sd, a, out)
        assert out.tobytes() == mujoco_to_ati_wrench(sd[a:a + 6]).tobytes()
    sd[3] = np.nan
    assert not ati_wrench(sd, 0, np.empty(6))
    sd[3] = np.inf
    assert not ati_wrench(sd, 1, np.empty(6)) and ati_wrench(sd, 4, np.empty(6))


def test_fast_constructors_make_the_dataclasses():
    """The hot path's FTSample / Observation / Command constructors build objects equal to
    (and of the same type and fields as) the dataclasses' own."""
    from palpsim.control.base import Command, Observation, _new_command, _new_observation
    from palpsim.sensors.ft import FTSample, _new_sample

    f, tq, sat = np.array([1.0, 2.0, 3.0]), np.zeros(3), np.zeros(6, bool)
    a, b = _new_sample(0.25, 250, f, tq, sat), FTSample(0.25, 250, f, tq, sat)
    assert type(a) is FTSample and vars(a) == vars(b) | {} and repr(a) == repr(b)
    args = (0.1, {"nano17": b}, f, np.eye(3), tq, 0.3, 1e-3, 0.5)
    o, r = _new_observation(*args), Observation(*args)
    assert type(o) is Observation and repr(o) == repr(r) and list(vars(o)) == list(vars(r))
    c, d = _new_command(f, {"x": 1.0}), Command(position=f, state={"x": 1.0})
    assert type(c) is Command and c == d and c.delta is None
    import dataclasses

    with __import__("pytest").raises(dataclasses.FrozenInstanceError):
        a.t = 1.0


def test_sample_ft_honours_an_instance_sample_and_an_old_pickle():
    """ArmRig.sample_ft's compiled read skips FTSensor.sample only for a plain sensor: one
    whose instance has its own ``sample`` (a monkeypatch) gets it called, and a sensor
    unpickled from before the noise scratch array existed still samples (the same stream)."""
    import pickle

    from palpsim.scenes.arm_rig import ArmRig
    from palpsim.scenes.robotic_palpation import arm_kinematics, location_simulation

    sim, _ = location_simulation("none", friction=0.0, viscoelastic=False)
    s = FTSensor("nano17", 1000.0, rng=np.random.default_rng(3))
    rig = ArmRig(sim, arm_kinematics(), ft_sensors={"nano17": s})
    rig.home()
    seen = []
    plain = s.sample
    s.sample = lambda t, w: seen.append(t) or plain(t, w)
    sim.step(1)
    rig.sample_ft()
    assert seen == [sim.time]
    del s.sample
    ref = pickle.loads(pickle.dumps(s))
    z = s.__dict__.pop("_z")  # pickled as by a version without the scratch array
    old = pickle.loads(pickle.dumps(s))
    s._z = z
    w = np.array([0.1, -0.2, 0.3, 0.0, 0.0, 0.0])
    a, b = old.sample(0.5, w), ref.sample(0.5, w)
    assert a[0].force.tobytes() == b[0].force.tobytes() and old.rng.bit_generator.state == ref.rng.bit_generator.state
