"""Seed 001 autonomous palpation (Konstantinova et al. 2017, "Control Algorithm").

Sequence, each step from the paper unless marked assumed:

1. *first indentation*, per ``init``: ``"project"`` (the default, the project's earlier
   reading) indents to ``first_indentation`` (assumed 4 mm: the paper gives no depth; 4 mm
   puts the AR loop's start at 4.5 mm, near the 5 mm of the static baseline, with the 6 mm
   limit 1.5 mm away) in ``first_indentation_s``; ``"paper"`` performs the paper's static
   indentation at the location, ``static_depth`` (paper: 5 mm) in ``static_ramp_s``
   (the static baseline's ramp, so both are the same measurement): the paper's threshold
   "was measured during simple force indentation test" (Results); either way its stiffness
   by eq. 2 after ``hold_s`` is the trial's *stiffness threshold* (``threshold_E``);
2. the second-order AR model is initialised by the forces of *two 0.25 mm indentations*;
3. the *palpation loop*, one iteration every 120 ms: read the force, predict the desired
   force with the reactive AR(2) model ``F_des[k] = mu - a1 (F[k-1] - mu) - a2 (F[k-2] - mu)``
   (a1 = -1.706, a2 = 0.721; ``mu`` per ``ar_mean``, below), then move along the normal in +-0.25 mm increments until
   ``|F - F_des| <= 0.01 N`` or the 120 ms pass. The force is compared once per settled
   depth: at the iteration's start and after each increment once the move has ended and
   the moving average holds only later samples (``settle_s``, 21 ms for MA-21); a step
   that could not settle before the iteration ends is not started (so at most 3 steps per
   iteration with 10 ms moves). The force at which the target was reached is the AR's next
   input; when it was not reached, the last measured force (at the iteration's end). The
   iteration's Young's modulus is eq. 2 of the force and kinematic indentation at its end
   (nu = 0.5, r = 4 mm);
4. throughout the loop a lateral sinusoid of 2 mm range at 22.3 Hz.

Reading of the AR's mean (``ar_mean``): the paper writes eq. 1 with the constant c = 0,
and fits the coefficients to demonstration forces with their mean removed (docs/analysis.md).
Read literally (``"zero"``, mu = 0) the recursion's gain is -a1 - a2 = 0.985 < 1 and the
desired force decays towards zero; read as an AR on deviations from an operating force,
``"initial"`` takes mu = the force at the end of the initialisation (the second 0.25 mm
indentation's) and ``"running"`` the mean of the last ``ar_mean_window`` AR inputs
(default 50 iterations = 6 s: over three time constants of the AR's slowest pole, 0.934 ->
14.6 iterations, so mu barely follows the AR's own modulation, and well inside the 55 s
trial so it follows the relaxing tissue). ``lateral_only`` has no AR: the option is
accepted and recorded there, and changes nothing.

Modes: ``"combined"`` (as above), ``"lateral_only"`` (sinusoid at a fixed 5 mm
indentation, the paper's ablation), ``"normal_only"`` (AR normal motion, no sinusoid).

The commanded depth never leaves ``[increment, max_depth]``: the paper's probe cannot go
past 6 mm, so the AR demand saturates at ``max_depth`` (assumed 5.75 mm, one increment
inside the runner's 6 mm safety limit) instead of tripping the safety stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..analysis import PAPER_REACTIVE_AR2
from ..contact_theory import hertz_stiffness_konstantinova
from ..errors import ConfigError, check_range
from ..scenes.robotic_palpation import PROBE_RADIUS
from .base import Command, Observation, _new_command
from .limits import SEED001_LIMITS as _L

__all__ = ["ARPalpationConfig", "ARPalpationController", "MODES", "AR_MEANS", "INITS", "Iteration", "min_jerk"]

MODES = ("combined", "lateral_only", "normal_only")
INITS = ("project", "paper")
"""``init`` options: the project's 4 mm first indentation, the paper's 5 mm static indentation."""
AR_MEANS = ("zero", "initial", "running")
"""``ar_mean`` readings: the literal c = 0, the force at the end of initialisation, a running mean."""


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on s in [0, 1] (zero speed and acceleration at both ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


@dataclass(frozen=True)
class ARPalpationConfig:
    """Parameters (SI); defaults are the paper's unless marked assumed.

    Attributes:
        mode: one of :data:`MODES`.
        loop_period_s: palpation loop interval [s] (paper: 120 ms).
        a1, a2: reactive AR(2) coefficients (paper: -1.706, 0.721; a0 = 1).
        ar_mean: the AR's mean ``mu`` [N], one of :data:`AR_MEANS` (see module; default
            ``"zero"``, the paper's text read literally).
        ar_mean_window: iterations of the ``"running"`` mean [-] (default 50, 6 s; see module).
        increment: normal motion step [m] (paper: 0.25 mm).
        force_tolerance: |F - F_des| that ends an iteration's motion [N] (paper: 0.01 N).
        lateral_range: peak-to-peak lateral motion [m] (paper: 2 mm).
        lateral_frequency_hz: lateral sinusoid frequency [Hz] (paper: 22.3 Hz).
        lateral_direction: (x, y) unit direction of the sinusoid (assumed: x, along the
            phantom's long side; the paper does not say).
        init: first-indentation protocol, one of :data:`INITS` (see module).
        first_indentation: depth of the ``"project"`` first indentation [m] (assumed 4 mm).
        static_depth: depth of the ``"paper"`` first (static) indentation [m] (paper: 5 mm).
        static_ramp_s: duration of the ``"paper"`` static indentation move [s] (assumed 2 s,
            :class:`~palpsim.control.static_indentation.StaticIndentationConfig`'s ramp).
        fixed_depth: depth of the ``lateral_only`` ablation [m] (paper: 5 mm).
        max_depth: deepest commanded indentation [m] (assumed 5.75 mm, see module).
        first_indentation_s: duration of the first indentation move [s] (assumed 1 s).
        increment_s: duration of one 0.25 mm move [s] (assumed 10 ms, 25 mm/s mean).
        check_delay_s: wait after a move ends before the force is compared [s]; None (the
            default) = ``filter_span / sensor_rate_hz`` (21 ms), the time after which the
            causal moving average holds only samples taken after the move (the old fixed
            10 ms, the filter's group delay, saw about half of a step).
        filter_span: moving-average span of the force the controller reads [samples]
            (human study: 21, the ``FTSensor`` filter; 1 = unfiltered).
        sensor_rate_hz: sample rate of that force [Hz] (assumed 1 kHz, the Nano17 stream).
        hold_s: hold before the threshold force is read [s] (assumed 120 ms, one loop).
        nu: Poisson's ratio in eq. 2 (paper: 0.5).
        radius: indenter radius in eq. 2 [m] (paper: 4 mm).
        rate_hz: controller tick rate [Hz] (assumed 1 kHz, the sensor rate).
    """

    mode: str = "combined"
    loop_period_s: float = 0.120
    a1: float = PAPER_REACTIVE_AR2[1]
    a2: float = PAPER_REACTIVE_AR2[2]
    ar_mean: str = "zero"
    ar_mean_window: int = 50
    increment: float = 0.25e-3
    force_tolerance: float = 0.01
    lateral_range: float = 2.0e-3
    lateral_frequency_hz: float = 22.3
    lateral_direction: tuple[float, float] = (1.0, 0.0)
    init: str = "project"
    first_indentation: float = _L.first_indentation_mm * 1e-3  # the seed 001 limits: one source
    static_depth: float = _L.static_depth_mm * 1e-3
    static_ramp_s: float = 2.0
    fixed_depth: float = _L.fixed_depth_mm * 1e-3
    max_depth: float = _L.max_depth_mm * 1e-3
    first_indentation_s: float = 1.0
    increment_s: float = 0.010
    check_delay_s: float | None = None
    filter_span: int = 21
    sensor_rate_hz: float = 1000.0
    hold_s: float = 0.120
    nu: float = 0.5
    radius: float = PROBE_RADIUS  # the probe's sphere (compiled part model)
    rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError("controller.mode", self.mode, f"one of {list(MODES)}")
        if self.ar_mean not in AR_MEANS:
            raise ConfigError("controller.ar_mean", self.ar_mean, f"one of {list(AR_MEANS)}")
        if isinstance(self.ar_mean_window, bool) or not isinstance(self.ar_mean_window, int) \
                or not 2 <= self.ar_mean_window <= 100_000:
            raise ConfigError("controller.ar_mean_window", self.ar_mean_window, "an integer in [2, 100000] iterations")
        check_range("controller.loop_period_s", self.loop_period_s, 0.0, 10.0, lo_inclusive=False, unit="s")
        check_range("controller.increment", self.increment, 0.0, 2e-3, lo_inclusive=False, unit="m")
        check_range("controller.force_tolerance", self.force_tolerance, 0.0, 1.0, lo_inclusive=False, unit="N")
        check_range("controller.lateral_range", self.lateral_range, 0.0, 10e-3, unit="m")
        check_range("controller.lateral_frequency_hz", self.lateral_frequency_hz, 0.0, 100.0, unit="Hz")
        if not math.isclose(math.hypot(*self.lateral_direction), 1.0, rel_tol=1e-6):
            raise ConfigError("controller.lateral_direction", self.lateral_direction, "a unit (x, y) vector")
        check_range("controller.max_depth", self.max_depth, self.increment, 30e-3, unit="m")
        check_range("controller.first_indentation", self.first_indentation, self.increment,
                    self.max_depth - 2 * self.increment, unit="m (room for the two AR-initialising increments)")
        if self.init not in INITS:
            raise ConfigError("controller.init", self.init, f"one of {list(INITS)}")
        if self.init == "paper":
            check_range("controller.static_depth", self.static_depth, self.increment,
                        self.max_depth - 2 * self.increment, unit="m (room for the two AR-initialising increments)")
        check_range("controller.static_ramp_s", self.static_ramp_s, 0.0, 60.0, lo_inclusive=False, unit="s")
        check_range("controller.fixed_depth", self.fixed_depth, 0.0, self.max_depth, lo_inclusive=False, unit="m")
        check_range("controller.first_indentation_s", self.first_indentation_s, 0.0, 60.0, lo_inclusive=False, unit="s")
        check_range("controller.increment_s", self.increment_s, 0.0, self.loop_period_s, lo_inclusive=False, unit="s")
        if isinstance(self.filter_span, bool) or not isinstance(self.filter_span, int) or not 1 <= self.filter_span <= 1000:
            raise ConfigError("controller.filter_span", self.filter_span, "an integer in [1, 1000] samples")
        check_range("controller.sensor_rate_hz", self.sensor_rate_hz, 1.0, 7000.0, unit="Hz")
        if self.check_delay_s is not None:
            check_range("controller.check_delay_s", self.check_delay_s, 0.0, self.loop_period_s, unit="s")
        if self.increment_s + self.settle_s > self.loop_period_s + 1e-12:
            raise ConfigError("controller.increment_s", self.increment_s,
                              f"increment_s + settle ({self.settle_s:g} s) <= loop_period_s = {self.loop_period_s:g} s "
                              "(a step must settle within one iteration)")
        check_range("controller.hold_s", self.hold_s, 0.0, 10.0, unit="s")
        check_range("controller.nu", self.nu, 0.0, 0.5, unit="-")
        check_range("controller.radius", self.radius, 0.0, 0.05, lo_inclusive=False, unit="m")
        check_range("controller.rate_hz", self.rate_hz, 1.0, 1000.0, unit="Hz")
        if self.rate_hz * self.increment_s < 2:
            raise ConfigError("controller.increment_s", self.increment_s, f">= 2 ticks (2 / rate_hz = {2 / self.rate_hz:g} s)")


    @property
    def settle_s(self) -> float:
        """Wait after a move ends before its force is compared [s] (``check_delay_s`` or
        the moving average's full span)."""
        return self.check_delay_s if self.check_delay_s is not None else self.filter_span / self.sensor_rate_hz


@dataclass(frozen=True)
class Iteration:
    """One palpation-loop iteration: start time [s], desired force [N], force at its end
    [N], kinematic indentation at its end [m], Young's modulus by eq. 2 [Pa], increments,
    the AR's mean mu used for its desired force [N] (NaN in ``lateral_only``), the commanded
    depth at its end [m], whether that depth is the floor (``increment``) or the cap
    (``max_depth``), whether a step past the floor / cap was wanted and refused, whether the
    desired force was reached (within ``force_tolerance`` at a settled check), when [s], and
    the force fed to the AR [N] (the reached force, else the force at the end)."""

    t: float
    f_desired: float
    force: float
    indentation: float
    E: float
    increments: int
    mu: float = math.nan
    depth_command: float = math.nan
    at_floor: bool = False
    at_cap: bool = False
    blocked_floor: bool = False
    blocked_cap: bool = False
    reached: bool = False
    t_reached: float = math.nan
    f_input: float = math.nan


class ARPalpationController:
    """The paper's autonomous palpation on the :class:`~palpsim.control.base.Controller` interface.

    After a run: ``threshold_E`` [Pa] (the first indentation's stiffness), ``threshold_force``
    [N] and ``threshold_indentation`` [m] (its force and kinematic depth), ``mu_initial``
    [N] (the force at the end of initialisation), ``iterations``
    (list of :class:`Iteration`), ``depth_steps`` (every commanded depth change [m]).
    """

    observation_only = True  # tick reads its Observation only (palpsim.control.base.Controller)

    def __init__(self, config: ARPalpationConfig | None = None) -> None:
        self.cfg = config or ARPalpationConfig()
        self.rate_hz = self.cfg.rate_hz
        self.reset(np.random.default_rng(0))

    # ---------------------------------------------------------------- interface
    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng  # the algorithm is deterministic given the observations
        self._phase = "start"
        self._done = False
        self._reason = ""
        self.threshold_E = math.nan
        self.mu_initial = math.nan
        self.threshold_force = math.nan
        self.threshold_indentation = math.nan
        self._mu = math.nan
        self.iterations: list[Iteration] = []
        self.depth_steps: list[float] = []
        self._forces: list[float] = []
        self.checks: list[tuple[float, float, float]] = []  # (t [s], force [N], F_des [N]) of every check
        self.move_starts: list[float] = []  # start time of every loop increment [s]
        self._reached = False
        self._t_reached = self._f_reached = math.nan
        self._move: tuple[float, float, float, float] | None = None  # t0, T, d0, d1
        self._depth = 0.0
        self._t_loop0 = math.nan

    @property
    def ar_inputs(self) -> tuple[float, ...]:
        """Every force fed to the AR so far [N]: the two initialising indentations', then one
        per closed iteration (empty in ``lateral_only``)."""
        return tuple(self._forces)

    @property
    def done(self) -> bool:
        return self._done

    @property
    def reason(self) -> str:
        return self._reason

    def tick(self, obs: Observation) -> Command:
        c = self.cfg
        t = obs.t
        if self._phase == "start":
            self._origin = np.array([obs.setpoint[0], obs.setpoint[1]])
            self._origin_xy = (float(self._origin[0]), float(self._origin[1]))
            self._z0 = obs.contact_height
            first = c.fixed_depth if c.mode == "lateral_only" else (
                c.static_depth if c.init == "paper" else c.first_indentation)
            ramp = c.static_ramp_s if c.init == "paper" else c.first_indentation_s
            self._start_move(t, first, ramp, quantised=False)
            self._phase = "first"
            self._t_wait = t + ramp + c.hold_s
        state: dict[str, float] = {}
        if self._phase == "first" and t >= self._t_wait - 1e-9:
            self.threshold_E = self._E(obs)
            self.threshold_force, self.threshold_indentation = obs.normal_force, obs.indentation
            state["threshold_E"] = self.threshold_E
            if c.mode == "lateral_only":
                self._begin_loop(t)
            else:
                self._phase = "init"
                self._start_move(t, self._depth + c.increment, c.increment_s)
                self._t_wait = t + c.increment_s + c.settle_s
        elif self._phase == "init" and t >= self._t_wait - 1e-9:
            self._forces.append(obs.normal_force)
            if len(self._forces) < 2:
                self._start_move(t, self._depth + c.increment, c.increment_s)
                self._t_wait = t + c.increment_s + c.settle_s
            else:
                self._begin_loop(t)
        if self._phase == "loop":  # also on the tick that began the loop
            self._loop(obs, state)
        return self._command(obs, t, state)

    # ---------------------------------------------------------------- internals
    def _E(self, obs: Observation) -> float:
        return float(hertz_stiffness_konstantinova(obs.normal_force, obs.indentation, self.cfg.radius, self.cfg.nu))

    def _start_move(self, t: float, depth: float, duration: float, quantised: bool = True) -> None:
        depth = min(max(depth, 0.0), self.cfg.max_depth)
        d_from = self._depth
        if quantised and depth != d_from:
            self.depth_steps.append(depth - d_from)
        self._move = (t, duration, d_from, depth)
        self._depth = depth

    def _depth_now(self, t: float) -> float:
        if self._move is None:
            return self._depth
        t0, T, d0, d1 = self._move
        return d0 + (d1 - d0) * min_jerk((t - t0) / T)

    def _moving(self, t: float) -> bool:
        return self._move is not None and t < self._move[0] + self._move[1] - 1e-9

    def _ar_mean(self) -> float:
        """The AR's mean mu [N] for the next desired force (see ``ar_mean``)."""
        c = self.cfg
        if c.ar_mean == "zero":
            return 0.0
        if c.ar_mean == "initial":
            return self._mu_init
        return float(np.mean(self._forces[-c.ar_mean_window:]))

    def _begin_loop(self, t: float) -> None:
        self._phase = "loop"
        # the force at the end of initialisation (the second 0.25 mm indentation's), the
        # "initial" reading's mu (NaN in lateral_only, which has no AR)
        self._mu_init = self._forces[-1] if self._forces else math.nan
        self.mu_initial = self._mu_init
        self._t_loop0 = t
        self._k = -1
        self._next_iter = t

    def _loop(self, obs: Observation, state: dict[str, float]) -> None:
        c = self.cfg
        t = obs.t
        if t >= self._next_iter - 1e-9:
            if self._k >= 0:  # close the previous iteration
                f = obs.normal_force
                E = self._E(obs)  # eq. 2 "at the end of each iteration"
                reached = c.mode != "lateral_only" and self._reached
                # the AR's next input: the force at which the target was reached, else the
                # last measured one ("last measured force value is used for the prediction")
                f_in = self._f_reached if reached else (f if c.mode != "lateral_only" else math.nan)
                self.iterations.append(Iteration(
                    self._iter_t, self._f_des, f, obs.indentation, E, self._n_inc, self._mu, self._depth,
                    self._depth <= c.increment + 1e-12, self._depth >= c.max_depth - 1e-12,
                    self._blocked_floor, self._blocked_cap, reached,
                    self._t_reached if reached else math.nan, f_in))
                state.update(E=E, force_iteration=f, indentation_iteration=obs.indentation)
                if c.mode != "lateral_only":
                    self._forces.append(f_in)
            self._k += 1
            self._iter_t = t
            self._next_iter = self._t_loop0 + (self._k + 1) * c.loop_period_s
            self._n_inc = 0
            self._blocked_floor = self._blocked_cap = False
            if c.mode == "lateral_only":
                self._f_des = math.nan
                self._mu = math.nan
            else:
                f1, f2 = self._forces[-1], self._forces[-2]
                self._mu = self._ar_mean()
                self._f_des = self._mu - c.a1 * (f1 - self._mu) - c.a2 * (f2 - self._mu)
                self._reached = False
                self._t_reached = self._f_reached = math.nan
                self._t_check = t
            state["F_desired"] = self._f_des
            state["F_ar_mean"] = self._mu
            state["iteration"] = float(self._k)
        if c.mode == "lateral_only" or self._reached or self._moving(t) or t < self._t_check - 1e-9:
            return
        err = self._f_des - obs.normal_force
        self.checks.append((t, obs.normal_force, self._f_des))
        if abs(err) <= c.force_tolerance:
            # the force at which the target was reached is the AR's next input
            self._reached = True
            self._t_reached, self._f_reached = t, obs.normal_force
            return
        # one check per settled depth ("at every indentation it is checked"): a check that
        # neither reaches the target nor starts a step is the iteration's last
        self._t_check = math.inf
        if t + c.increment_s + c.settle_s > self._next_iter + 1e-9:
            return  # a step now could not settle through the filter before the iteration ends
        step = c.increment if err > 0 else -c.increment
        target = self._depth + step
        if target > c.max_depth + 1e-12 or target < c.increment - 1e-12:
            # at the workspace edge: wait for the iteration to end (logged once per iteration)
            if target > c.max_depth + 1e-12:
                self._blocked_cap = True
            else:
                self._blocked_floor = True
            return
        self._start_move(t, target, c.increment_s)
        self._n_inc += 1
        self._t_check = t + c.increment_s + c.settle_s
        self.move_starts.append(t)

    def _command(self, obs: Observation, t: float, state: dict[str, float]) -> Command:
        c = self.cfg
        d = self._depth_now(t)
        x, y = self._origin_xy  # Python floats: the same float64 arithmetic as on the (2,) arrays
        if self._phase == "loop" and c.mode != "normal_only" and c.lateral_range > 0:
            s = 0.5 * c.lateral_range * math.sin(2.0 * math.pi * c.lateral_frequency_hz * (t - self._t_loop0))
            dx, dy = c.lateral_direction
            x, y = x + s * float(dx), y + s * float(dy)
        state["depth_command"] = d
        return _new_command(np.array([x, y, self._z0 - d]), state)  # = Command(position=..., state=state)
