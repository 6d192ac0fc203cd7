"""The fused control loop (palpsim.env._fused) gives the Python step path's trial bit for bit,
through every way back to the Python path, and after an error."""

import numpy as np
import pytest

import palpsim.env._arm_step as K
import palpsim.env._fused as F
from palpsim.control.base import RunnerConfig, run_controller
from palpsim.errors import SimulationDiverged
from palpsim.experiments.konstantinova2017.trial import (RNG_STREAMS, KonstantinovaParams, build_location,
                                                          make_controller)
from palpsim.rngs import spawn_streams
from palpsim.scenes.robotic_palpation import arm_kinematics
from palpsim.sensors.ft import FTSensor


def _trial(strategy, duration, *, fused, controller_wrap=None, shared_rng=False, on_step=None):
    p = KonstantinovaParams(location="d9", strategy=strategy, duration_s=duration, mesh_size_mm=1.5)
    sim, site = build_location(p)
    streams = spawn_streams(np.random.default_rng(7), RNG_STREAMS)
    rng_ctrl = streams["controller"]
    rng_ft = rng_ctrl if shared_rng else streams["nano17"]
    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=rng_ft, filter_span=p.filter_span)}
    ctrl = make_controller(p)
    if controller_wrap is not None:
        ctrl = controller_wrap(ctrl, sim)
    cfg = RunnerConfig(max_indentation=p.max_indentation_mm * 1e-3, force_limit=p.force_limit_N)
    saved = F.ENABLED
    F.ENABLED = fused
    try:
        err, log = None, None
        try:
            log = run_controller(sim, ctrl, duration, ft, arm_kinematics(), site_xy=site, rng=rng_ctrl, config=cfg,
                                 on_step=on_step)
        except SimulationDiverged as exc:
            err = str(exc)
    finally:
        F.ENABLED = saved
    return log, err, sim, ft["nano17"], streams


def _assert_same_log(a, b):
    for n in a.ft:
        for k in ("time", "force", "torque"):
            assert a.ft[n][k].tobytes() == b.ft[n][k].tobytes(), (n, k)
    for group in ("poses", "commands", "ground_truth", "controller"):
        ga, gb = getattr(a, group), getattr(b, group)
        assert ga.keys() == gb.keys()
        for k in ga:
            assert ga[k].shape == gb[k].shape and ga[k].tobytes() == gb[k].tobytes(), (group, k)
    for k in ("contact_height", "reason", "t_touch", "t_end", "max_kinematic_indentation"):
        assert getattr(a, k) == getattr(b, k), k


def _assert_same_state(ra, rb):
    (_, _, sa, fa, sta), (_, _, sb, fb, stb) = ra, rb
    pa, pb = sa.phantom, sb.phantom
    for k in ("active", "xi", "f", "f_el", "h", "_touched"):
        assert getattr(pa, k).tobytes() == getattr(pb, k).tobytes(), k
    for k in ("time", "_version", "footprint_releases", "rim_contact_steps", "_tangential_rounds"):
        assert getattr(pa, k) == getattr(pb, k), k
    assert pa._uw.tobytes() == pb._uw.tobytes() and pa._u0w.tobytes() == pb._u0w.tobytes()
    la, lb = pa.last, pb.last
    for k in ("force_on_probe", "torque_on_probe", "base_force", "base_torque"):
        assert getattr(la, k).tobytes() == getattr(lb, k).tobytes(), k
    assert (la.max_indentation, la.n_active, la.iterations, la.residual) == \
        (lb.max_indentation, lb.n_active, lb.iterations, lb.residual)
    assert sa.last is pa.last and sb.last is pb.last
    for k in ("_next_k", "_t_last", "_ring_n", "n_saturated"):
        assert getattr(fa, k) == getattr(fb, k), k
    for k in ("_held", "_ring", "_ring_sum", "tare_offset"):
        assert getattr(fa, k).tobytes() == getattr(fb, k).tobytes(), k
    assert [r.tobytes() for r in fa._raw_hist] == [r.tobytes() for r in fb._raw_hist]
    assert fa.latest.t == fb.latest.t and fa.latest.k == fb.latest.k
    assert fa.latest.force.tobytes() == fb.latest.force.tobytes()
    for n in sta:
        assert sta[n].bit_generator.state == stb[n].bit_generator.state, n
    da, db = sa.data, sb.data
    for k in ("qpos", "qvel", "ctrl", "xfrc_applied", "sensordata"):
        assert getattr(da, k).tobytes() == getattr(db, k).tobytes(), k
    assert da.time == db.time


class _Count:
    """Counts the compiled calls' answers (and can force the ways back to the Python path)."""

    def __init__(self, monkeypatch, nothing_every=0, servo_every=0, ft_every=0, sense_every=0):
        self.pre_answers, self.check_answers, self.post_answers, self.syncs = [], [], [], 0
        pre, check, sample, sync = K.pre, K.post_check, K.post_sample, F.FusedArm.sync
        i_mask = K.pre.py_func.__code__.co_varnames.index("work_mask")
        i_site, i_prs = (K.post_sample.py_func.__code__.co_varnames.index(k) for k in ("sxpos", "prs"))

        def counted_pre(*a):
            n = len(self.pre_answers)
            if nothing_every and n % nothing_every == nothing_every - 1:
                r = K.PRE_NOTHING  # "nothing changed": the Python path does the step
            else:
                if servo_every and n % servo_every == servo_every - 1:
                    a = list(a)
                    a[i_mask] = np.zeros_like(a[i_mask])  # the working set "does not cover": Python phantom step
                r = pre(*a)
            self.pre_answers.append(r)
            return r

        def counted_check(*a):
            n = len(self.check_answers)
            r = K.CHECK_FT if ft_every and n % ft_every == ft_every - 1 else check(*a)  # CHECK_FT: nothing done
            self.check_answers.append(r)
            return r

        def counted_sample(*a):
            n = len(self.post_answers)
            if sense_every and n % sense_every == sense_every - 1:
                a = list(a)
                a[i_site] = a[i_site].copy()
                a[i_site][a[i_prs], 0] = 0.0  # a TCP x of exactly 0: the Python path senses
            r = sample(*a)
            self.post_answers.append(r)
            return r

        def counted_sync(fa):
            self.syncs += 1
            return sync(fa)

        monkeypatch.setattr(K, "pre", counted_pre)
        monkeypatch.setattr(K, "post_check", counted_check)
        monkeypatch.setattr(K, "post_sample", counted_sample)
        monkeypatch.setattr(F.FusedArm, "sync", counted_sync)


@pytest.mark.parametrize("strategy", ["combined", "lateral_only"])
def test_fused_trial_is_the_python_trial_bit_for_bit(monkeypatch, strategy):
    ref = _trial(strategy, 0.8, fused=False)
    c = _Count(monkeypatch)
    got = _trial(strategy, 0.8, fused=True)
    assert ref[1] is None and got[1] is None
    _assert_same_log(ref[0], got[0])
    _assert_same_state(ref, got)
    # the control phase took the fused step (every step: no working-set rebuild here)
    n_ctrl = int(np.sum(ref[0].poses["time"] > ref[0].t_touch + 1e-9))
    assert c.pre_answers.count(K.PRE_DONE) == n_ctrl > 700
    assert c.post_answers.count(K.POST_DONE) == n_ctrl
    assert c.check_answers.count(1) == n_ctrl  # one Nano17 sample per 1 ms step


def test_every_way_back_to_the_python_path_is_bit_identical(monkeypatch):
    ref = _trial("combined", 0.6, fused=False)
    monkeypatch.setattr(F, "_BLOCK", 37)  # write-backs and noise blocks every 37 steps
    c = _Count(monkeypatch, nothing_every=13, servo_every=11, ft_every=17, sense_every=19)
    got = _trial("combined", 0.6, fused=True)
    assert got[1] is None
    _assert_same_log(ref[0], got[0])
    _assert_same_state(ref, got)
    for answer in (K.PRE_NOTHING, K.PRE_SERVO, K.PRE_DONE):
        assert c.pre_answers.count(answer) > 10, answer
    assert c.check_answers.count(K.CHECK_FT) > 10 and c.check_answers.count(1) > 300
    for answer in (K.POST_SENSE, K.POST_DONE):
        assert c.post_answers.count(answer) > 10, answer
    assert c.syncs > 100  # the full blocks of 37 rows among them


def _nan_after(n_ticks):
    def wrap(ctrl, sim):
        tick = ctrl.tick
        count = [0]

        def bad_tick(obs):
            count[0] += 1
            if count[0] == n_ticks:
                sim.data.qvel[0] = np.nan  # the state diverges in the next physics step
            return tick(obs)

        ctrl.tick = bad_tick
        return ctrl
    return wrap


def test_a_divergence_raises_the_same_error_and_keeps_the_same_state(monkeypatch):
    ref = _trial("combined", 0.5, fused=False, controller_wrap=_nan_after(150))
    c = _Count(monkeypatch)
    got = _trial("combined", 0.5, fused=True, controller_wrap=_nan_after(150))
    assert ref[1] is not None and got[1] == ref[1]
    assert K.CHECK_STATE in c.check_answers
    _assert_same_state(ref, got)


def test_why_not_fused_names_the_reason():
    from palpsim.env.arm import ArmCore
    from palpsim.env.runner import _Recorder

    p = KonstantinovaParams(location="d9", strategy="combined", duration_s=0.1, mesh_size_mm=1.5)
    sim, site = build_location(p)
    rng = np.random.default_rng(0)
    ft = {"nano17": FTSensor("nano17", 1000.0, p.noise_scale, rng=rng, filter_span=p.filter_span)}
    core = ArmCore(sim, arm_kinematics(), ft)
    core.home()
    core.place(core.rig.site_point(site) + np.array([0.0, 0.0, 0.01]))
    rec = _Recorder(core)
    assert "not yet sampled" in F.why_not_fused(core, rec)
    for _ in range(3):
        core.command(core.setpoint.copy())
        core.advance()
    assert F.why_not_fused(core, rec) == ""
    assert "on_samples" in F.why_not_fused(core, None)  # the recorder's callback, but no recorder
    core.ft["other"] = FTSensor("nano17", 1000.0, rng=np.random.default_rng(1))
    assert "more than one" in F.why_not_fused(core, rec)
    del core.ft["other"]
    core.set_frame(np.zeros(3), np.eye(3))  # an identity frame given explicitly is a site frame
    assert "site frame" in F.why_not_fused(core, rec)
    saved = F.ENABLED
    F.ENABLED = False
    try:
        assert "disabled" in F.why_not_fused(core, rec)
    finally:
        F.ENABLED = saved


def test_shared_generator_and_observers_take_the_fused_loop_bit_for_bit(monkeypatch):
    """The noise is drawn where the Python path draws it, so a generator shared by the sensor
    and the controller, a controller that reads the simulation at its ticks and an on_step
    observer see the Python path's numbers."""
    seen = {False: [], True: []}

    def reader(fused):
        def wrap(ctrl, sim):
            tick = ctrl.tick

            def reading_tick(obs):
                last = sim.phantom.last  # what a controller closing over the simulation reads
                seen[fused].append((obs.t, last.force_on_probe.tobytes(), last.max_indentation, sim.phantom.time,
                                    sim.phantom._version, sim.phantom._uw.tobytes()))
                return tick(obs)

            ctrl.tick = reading_tick
            return ctrl
        return wrap

    stepped = {False: [], True: []}

    def observer(fused):
        def on_step(sim):
            ft = sim.phantom.last
            stepped[fused].append((sim.time, ft.force_on_probe.tobytes(), sim.phantom.rim_contact_steps))
        return on_step

    ref = _trial("combined", 0.4, fused=False, shared_rng=True, controller_wrap=reader(False), on_step=observer(False))
    c = _Count(monkeypatch)
    got = _trial("combined", 0.4, fused=True, shared_rng=True, controller_wrap=reader(True), on_step=observer(True))
    _assert_same_log(ref[0], got[0])
    _assert_same_state(ref, got)
    assert seen[True] == seen[False] and len(seen[True]) > 300
    assert stepped[True] == stepped[False] and len(stepped[True]) > 1000
    assert c.pre_answers.count(K.PRE_DONE) > 300


def _env_episode(fused, steps=30, lateral=False):
    from palpsim.env import PalpationCore, PalpationEnvConfig

    saved = F.ENABLED
    F.ENABLED = fused
    try:
        core = PalpationCore(PalpationEnvConfig(location="d9", duration_s=1.0))
        res = [core.reset(seed=5)]
        for k in range(steps):
            dz = -0.25e-3 if -res[-1].position[2] < 1.5e-3 else 0.0
            dx = 0.2e-3 * np.sin(0.7 * k) if lateral else 0.0
            res.append(core.step(np.array([dx, 0.0, dz])))
            if res[-1].terminated or res[-1].truncated:
                break
        return core, res
    finally:
        F.ENABLED = saved


def test_gymnasium_core_steps_the_fused_loop_bit_for_bit(monkeypatch):
    ref_core, ref = _env_episode(False, lateral=True)
    c = _Count(monkeypatch)
    got_core, got = _env_episode(True, lateral=True)
    assert got_core._fused is not None and ref_core._fused is None
    assert c.pre_answers.count(K.PRE_DONE) >= 20 * ref_core.n_sub
    assert len(ref) == len(got)
    for a, b in zip(ref, got):
        for k in ("force", "torque", "position"):
            assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k
        assert (a.terminated, a.truncated, a.reason) == (b.terminated, b.truncated, b.reason)
        assert a.info["true_force"].tobytes() == b.info["true_force"].tobytes()
        assert a.info["indentation"] == b.info["indentation"] and a.info["t"] == b.info["t"]
    assert any(r.info["true_force"][2] > 0.1 for r in got)  # it pressed (~0.17 N at 1.75 mm)
    ra, rb = ref_core.ft, got_core.ft
    assert ra.rng.bit_generator.state == rb.rng.bit_generator.state
    assert [r.tobytes() for r in ra._raw_hist] == [r.tobytes() for r in rb._raw_hist]
    assert ref_core.sim.phantom.f.tobytes() == got_core.sim.phantom.f.tobytes()
    assert ref_core.sim.data.qpos.tobytes() == got_core.sim.data.qpos.tobytes()


def test_a_bad_palpsim_fused_loop_value_names_the_variable():
    import os
    import subprocess
    import sys

    env = dict(os.environ, PALPSIM_FUSED_LOOP="yes")
    r = subprocess.run([sys.executable, "-c", "import palpsim.env._fused"], capture_output=True, text=True, env=env)
    assert r.returncode != 0 and "PALPSIM_FUSED_LOOP" in r.stderr and "0 (the Python step path) or 1" in r.stderr
