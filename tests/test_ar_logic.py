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
    def __init__(self, span=21, m=0.0, relax=0.0, relax_tau=0.5, gain=None):
        self.span, self.m, self.relax, self.tau = span, m, relax, relax_tau
        self.gain = gain  # optional g(t): the tissue's stiffness scale over time [-]
        self.hist: list[float] = []
        self.log: list[tuple[float, float, float]] = []  # t, filtered force, commanded depth
        self._d_prev = 0.0
        self._t_change = 0.0

    def force(self, t: float, d: float) -> float:
        if abs(d - self._d_prev) > 1e-12:
            self._t_change, self._d_prev = t, d
        f = K * max(d, 0.0) ** 1.5 * (1.0 + self.m * math.sin(2 * math.pi * 22.3 * t))
        if self.gain is not None:
            f *= self.gain(t)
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


def test_literal_gain_below_one_operating_gain_one():
    # constant inputs F: the literal reading asks for (1.706 - 0.721) F = 0.985 F, the
    # running mean over the last 2 (mu = F) for F itself
    for ar_mean, gain in (("zero", 0.985), ("running", 1.0)):
        c = ARPalpationController(_cfg(mode="normal_only", ar_mean=ar_mean, ar_mean_window=2,
                                       first_indentation=4e-3))
        Plant().run(c, 2.0)
        i = c.iterations[-1]
        f_in = c.ar_inputs[-2]
        assert c.ar_inputs[-3] == pytest.approx(f_in, rel=1e-9)  # the plant holds: equal inputs
        assert i.f_desired == pytest.approx(gain * f_in, rel=1e-9)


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
    # the tissue stiffens 11x: holding the initial force needs less depth than the floor
    c = ARPalpationController(_cfg(mode="normal_only", ar_mean="initial", first_indentation=0.25e-3))
    Plant(gain=lambda t: 1.0 + 10.0 * min(max(t - 1.0, 0.0) / 2.0, 1.0)).run(c, 5.0)
    it = c.iterations
    assert min(i.depth_command for i in it) == pytest.approx(c.cfg.increment)
    assert any(i.at_floor for i in it) and any(i.blocked_floor for i in it)
    assert not any(i.at_cap or i.blocked_cap for i in it)
    # the tissue softens 11x: holding the 5.5 mm force needs more depth than the cap
    c = ARPalpationController(_cfg(mode="normal_only", ar_mean="initial", init="paper"))
    Plant(gain=lambda t: 1.0 / (1.0 + 10.0 * min(max(t - 2.5, 0.0) / 2.0, 1.0))).run(c, 7.0)
    it = c.iterations
    assert max(i.depth_command for i in it) == pytest.approx(c.cfg.max_depth)
    assert any(i.at_cap for i in it) and any(i.blocked_cap for i in it)
    assert not any(i.at_floor or i.blocked_floor for i in it)


def test_init_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="controller.init"):
        ARPalpationConfig(init="surface")
    with pytest.raises(ConfigError, match="controller.static_depth"):
        ARPalpationConfig(init="paper", static_depth=5.6e-3)  # no room for the two increments under 5.75 mm
