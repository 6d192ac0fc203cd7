"""The seed 001 AR controller's logic on a scripted plant (no FE, no MuJoCo: milliseconds).

The plant: the probe follows the commanded depth exactly; the true force is Hertz,
F = (4/3) E / (1 - nu^2) sqrt(R) d^1.5 (E = 16.5 kPa, the RTV6166 site's static
stiffness; R = 4 mm), times an optional lateral modulation (1 + m sin(2 pi 22.3 t)) and an
optional slow relaxation; the sensor is the causal moving average of ``span`` 1 kHz samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from palpsim.control.ar_palpation import AR_MEANS, ARPalpationConfig, ARPalpationController
from palpsim.control.base import Observation
from palpsim.errors import ConfigError

E0, R, NU = 16.5e3, 4e-3, 0.5
K = 4.0 / 3.0 * E0 / (1 - NU**2) * math.sqrt(R)


class Plant:
    def __init__(self, span=21, m=0.0, relax=0.0, relax_tau=0.5):
        self.span, self.m, self.relax, self.tau = span, m, relax, relax_tau
        self.hist: list[float] = []
        self.log: list[tuple[float, float, float]] = []  # t, filtered force, commanded depth
        self._d_prev = 0.0
        self._t_change = 0.0

    def force(self, t: float, d: float) -> float:
        if abs(d - self._d_prev) > 1e-12:
            self._t_change, self._d_prev = t, d
        f = K * max(d, 0.0) ** 1.5 * (1.0 + self.m * math.sin(2 * math.pi * 22.3 * t))
        # relaxation: the force falls by ``relax`` (fraction) with time constant tau after each move
        return f * (1.0 - self.relax * (1.0 - math.exp(-(t - self._t_change) / self.tau)))

    def run(self, ctrl: ARPalpationController, duration_s: float):
        ctrl.reset(np.random.default_rng(0))
        z0 = 0.0
        sp = np.array([0.0, 0.0, z0])
        d = 0.0
        for k in range(int(round(duration_s * 1000))):
            t = k / 1000.0
            self.hist.append(self.force(t, d))
            f = float(np.mean(self.hist[-self.span:]))
            obs = Observation(t, {}, np.array([sp[0], sp[1], z0 - d]), np.eye(3), sp.copy(), z0, d, f)
            cmd = ctrl.tick(obs)
            self.log.append((t, f, d))
            sp = np.asarray(cmd.position, float)
            d = z0 - sp[2]
            if ctrl.done:
                break
        return np.array(self.log)


def _cfg(**kw):
    kw.setdefault("first_indentation_s", 0.3)
    kw.setdefault("hold_s", 0.05)
    return ARPalpationConfig(**kw)


@pytest.mark.parametrize("mode", ["combined", "normal_only"])
def test_ar_mean_sets_the_recursion(mode):
    for ar_mean in AR_MEANS:
        c = ARPalpationController(_cfg(mode=mode, ar_mean=ar_mean, ar_mean_window=5))
        Plant(m=0.05 if mode == "combined" else 0.0).run(c, 3.0)
        it = c.iterations
        assert len(it) >= 15
        inputs = list(c.ar_inputs)
        # every desired force is the AR(2) on deviations from the iteration's mu
        for k, i in enumerate(it):
            f1, f2 = inputs[k + 1], inputs[k]
            mu = {"zero": 0.0, "initial": c.mu_initial, "running": float(np.mean(inputs[max(0, k + 2 - 5):k + 2]))}[ar_mean]
            assert i.mu == pytest.approx(mu, abs=1e-12)
            assert i.f_desired == pytest.approx(mu + 1.706 * (f1 - mu) - 0.721 * (f2 - mu), abs=1e-12)
        if ar_mean == "initial":
            assert c.mu_initial == pytest.approx(inputs[1])  # the second initialising indentation's force


def test_literal_reading_decays_to_the_floor_operating_reading_does_not():
    # noise-free Hertz plant from 4.5 mm: the literal recursion (gain 0.985) walks the probe
    # down to the 0.25 mm floor; on deviations from the initial force it never decays (here
    # the rising initialising pair carries it up to the cap, where |0.015 (F - mu)| < 0.01 N
    # holds it)
    out = {}
    for ar_mean in ("zero", "initial"):
        c = ARPalpationController(_cfg(mode="normal_only", ar_mean=ar_mean, first_indentation=4e-3))
        Plant().run(c, 12.0)
        out[ar_mean] = c
    lit, op = out["zero"], out["initial"]
    assert lit.iterations[-1].depth_command == pytest.approx(0.25e-3) and lit.iterations[-1].force < 0.01
    assert min(i.depth_command for i in op.iterations) >= 4.5e-3 - 1e-12
    for c, mu in ((lit, 0.0), (op, op.mu_initial)):
        i, (f2, f1) = c.iterations[-1], c.ar_inputs[-3:-1]
        assert f1 == pytest.approx(f2, rel=1e-12)  # settled: equal inputs
        assert i.f_desired == pytest.approx(mu + 0.985 * (f1 - mu), rel=1e-9)


def test_ar_mean_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="controller.ar_mean"):
        ARPalpationConfig(ar_mean="mean")
    with pytest.raises(ConfigError, match="controller.ar_mean_window"):
        ARPalpationConfig(ar_mean="running", ar_mean_window=1)
    with pytest.raises(ConfigError, match="controller.ar_mean_window"):
        ARPalpationConfig(ar_mean_window=2.5)


def test_lateral_only_accepts_ar_mean_and_has_no_ar():
    c = ARPalpationController(_cfg(mode="lateral_only", ar_mean="initial"))
    Plant(m=0.05).run(c, 1.5)
    assert c.iterations and all(math.isnan(i.f_desired) and math.isnan(i.mu) for i in c.iterations)


def test_paper_init_static_indentation_is_threshold_then_two_increments():
    c = ARPalpationController(_cfg(mode="combined", init="paper", ar_mean="initial"))
    log = Plant().run(c, 4.0)
    t, d = log[:, 0], log[:, 2]
    t_first = c.cfg.static_ramp_s + c.cfg.hold_s
    assert d[t < t_first - 1e-3].max() == pytest.approx(5.0e-3, abs=1e-12)  # the static 5 mm indentation
    assert c.threshold_indentation == pytest.approx(5.0e-3, abs=1e-12)
    assert c.threshold_E == pytest.approx(E0, rel=2e-3)  # eq. 2 inverts Hertz at the settled 5 mm
    np.testing.assert_allclose(c.depth_steps[:2], [0.25e-3, 0.25e-3], atol=1e-15)  # two 0.25 mm indentations
    assert d[np.searchsorted(t, c.iterations[0].t)] == pytest.approx(5.5e-3, abs=1e-12)  # then the loop
    assert c.iterations[0].t > t_first


def test_floor_and_cap_hits_are_logged():
    # the two runs of the test above: the literal reading ends at the floor, the
    # operating-force one at the cap (both noise-free, from 4.5 mm)
    for ar_mean, edge in (("zero", "floor"), ("initial", "cap")):
        c = ARPalpationController(_cfg(mode="normal_only", ar_mean=ar_mean, first_indentation=4e-3))
        Plant().run(c, 12.0)
        it = c.iterations
        want = c.cfg.increment if edge == "floor" else c.cfg.max_depth
        assert [i.depth_command == pytest.approx(want) for i in it] == [getattr(i, f"at_{edge}") for i in it]
        assert any(getattr(i, f"at_{edge}") for i in it)
        # a refused step is logged only where the probe sits at that edge
        for e, d in (("floor", c.cfg.increment), ("cap", c.cfg.max_depth)):
            assert all(i.depth_command == pytest.approx(d) for i in it if getattr(i, f"blocked_{e}"))
        assert any(i.blocked_cap for i in it)  # both runs try to step past the cap once


def test_init_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="controller.init"):
        ARPalpationConfig(init="surface")
    with pytest.raises(ConfigError, match="controller.static_depth"):
        ARPalpationConfig(init="paper", static_depth=5.6e-3)  # no room for the two increments under 5.75 mm


def _loop_plant(**kw):
    c = ARPalpationController(_cfg(mode="combined", init="project", first_indentation=2.0e-3, ar_mean="initial"))
    plant = Plant(**kw)
    log = plant.run(c, 6.0)
    return c, log


def test_checks_wait_until_the_step_has_settled_through_the_filter():
    # with the old fixed 10 ms the check saw the 21-sample average half way through the step
    c, log = _loop_plant(m=0.05)
    assert c.cfg.settle_s == pytest.approx(0.021)
    assert len(c.move_starts) >= 20
    checks = np.array([ch[0] for ch in c.checks])
    for t0 in c.move_starts:
        nxt = checks[checks > t0 + 1e-9]
        assert len(nxt) and nxt[0] >= t0 + c.cfg.increment_s + c.cfg.settle_s - 1e-9
        # and the force compared is the filter's settled reading: all 21 samples after the move
        k = int(np.searchsorted(log[:, 0], nxt[0] - 1e-9))
        d = log[k - c.cfg.filter_span + 1:k + 1, 2]
        assert np.ptp(d) == 0.0


def test_no_step_starts_that_cannot_settle_before_the_iteration_ends():
    c, _ = _loop_plant(m=0.05)
    ends = np.array([i.t for i in c.iterations] + [c.iterations[-1].t + c.cfg.loop_period_s])
    for t0 in c.move_starts:
        j = int(np.searchsorted(ends, t0 + 1e-9))  # the iteration that started the step ends at ends[j]
        assert t0 + c.cfg.increment_s + c.cfg.settle_s <= ends[j] + 1e-9
    assert max(i.increments for i in c.iterations) <= 3  # 120 ms / (10 + 21) ms


def test_ar_is_fed_the_force_at_which_the_target_was_reached():
    # a tissue that relaxes 30 % within ~0.1 s of each move: the force at the iteration's end is
    # well below the one that met the target, so feeding the end force would be a different input
    c, log = _loop_plant(relax=0.3, relax_tau=0.05)
    reached = [i for i in c.iterations if i.reached]
    assert len(reached) >= 5
    for i in reached:
        assert abs(i.f_input - i.f_desired) <= c.cfg.force_tolerance + 1e-12
        k = int(np.searchsorted(log[:, 0], i.t_reached - 1e-9))
        assert i.f_input == log[k, 1]  # the reading at the reaching check
    assert any(abs(i.force - i.f_input) > c.cfg.force_tolerance for i in reached)
    assert c.ar_inputs[2:2 + len(c.iterations)] == tuple(i.f_input for i in c.iterations)
    not_reached = [i for i in c.iterations if not i.reached]
    assert all(i.f_input == i.force for i in not_reached)


def test_settle_config():
    assert ARPalpationConfig(filter_span=1).settle_s == pytest.approx(0.001)
    assert ARPalpationConfig(check_delay_s=0.042).settle_s == pytest.approx(0.042)
    with pytest.raises(ConfigError, match="controller.filter_span"):
        ARPalpationConfig(filter_span=0)
    with pytest.raises(ConfigError, match="controller.increment_s"):
        ARPalpationConfig(check_delay_s=0.115)  # 10 ms + 115 ms cannot settle in a 120 ms iteration
