"""Built-in trial kinds.

``hertz_analytic``: a rigid sphere pressed into an elastic layer bonded to a rigid base,
force from Hertz x Dimitriadis (:func:`palpsim.contact_theory.dimitriadis_force`), with
seeded Gaussian sensor noise. Cheap and exact: the campaign machinery's reference kind
until the FE phantom kinds are registered. With ``online_fit = true`` an online
estimator fits modulus and contact point by Gauss-Newton over a sliding window at every
step (real compute; used by ``palpsim bench campaign``).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from ..contact_theory import dimitriadis_force, hertz_contact_radius, hertz_stiffness_konstantinova
from .spec import _check_existing_file
from .trials import TrialContext, TrialParams, TrialResult, register_trial_kind

__all__ = ["HertzAnalyticParams", "run_hertz_analytic", "hertz_surface_displacement"]

BUILTIN_TRAJECTORIES = ("ramp", "ramp_hold", "triangle")
# Footprint of the phantom drawn in Rerun [m]; assumed: the 50 mm cylinder of
# palpsim.tissue.PhantomSpec's default, drawn as a square block (display only).
_DRAW_HALF_WIDTH = 0.025
# Central-difference step of the estimator's Jacobian [m]; assumed: 1e-7 m, far below
# the 1e-5..1e-2 m depths of interest and far above float64 rounding at those depths.
_FD_STEP = 1e-7


class HertzAnalyticParams(TrialParams):
    """Parameters of ``hertz_analytic`` (mm and kPa at the edge, SI inside)."""

    E_kpa: float = Field(gt=0, le=1e6, description="Young's modulus of the layer [kPa]")
    nu: float = Field(0.49, ge=0, lt=0.5, description="Poisson's ratio [-]")
    radius_mm: float = Field(4.0, gt=0, le=100, description="indenter sphere radius [mm] (seed 001: 4 mm)")
    thickness_mm: float = Field(20.0, gt=0, le=1000, description="layer thickness [mm]")
    depth_mm: float = Field(2.0, gt=0, description="maximum indentation depth [mm], < thickness_mm")
    approach_mm: float = Field(0.5, ge=0, le=100, description="start height of the sphere's tip above the surface [mm]")
    speed_mm_s: float = Field(1.0, gt=0, le=1000, description="indentation speed [mm/s]")
    hold_s: float = Field(1.0, ge=0, le=3600, description="hold at depth for 'ramp_hold' [s]")
    trajectory: str = Field("ramp", description="'ramp', 'ramp_hold', 'triangle' or a CSV file t_s,depth_mm")
    n_steps: int = Field(200, ge=2, le=2_000_000, description="number of samples")
    noise_N: float = Field(0.0, ge=0, le=100, description="force sensor noise, standard deviation [N]")
    noise_Nm: float = Field(0.0, ge=0, le=10, description="torque sensor noise, standard deviation [N m]")
    bonded: bool = Field(True, description="layer bonded to its base (Dimitriadis bonded coefficients)")
    online_fit: bool = Field(False, description="run the sliding-window (E, contact point) estimator each step")
    fit_window: int = Field(200, ge=8, le=100_000, description="estimator window [samples]")
    fit_iterations: int = Field(4, ge=1, le=50, description="Gauss-Newton iterations per step")
    diverge_at_step: int | None = Field(None, ge=0, description="inject a NaN force at this step (tests)")

    @field_validator("depth_mm")
    @classmethod
    def _depth_below_thickness(cls, v: float, info: ValidationInfo) -> float:
        h = info.data.get("thickness_mm")
        if h is not None and v >= h:
            raise ValueError(f"< thickness_mm = {h:g}")
        return v

    @field_validator("trajectory")
    @classmethod
    def _trajectory(cls, v: str, info: ValidationInfo) -> str:
        if v in BUILTIN_TRAJECTORIES:
            return v
        if not v.lower().endswith(".csv"):
            raise ValueError(f"one of {', '.join(map(repr, BUILTIN_TRAJECTORIES))} or a path to a .csv file (t_s,depth_mm)")
        return _check_existing_file(v, info)


def _tip_trajectory(p: HertzAnalyticParams, ctx: TrialContext) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and tip height z [m] (z < 0 inside the tissue) at ``n_steps`` samples."""
    d, a, v = p.depth_mm * 1e-3, p.approach_mm * 1e-3, p.speed_mm_s * 1e-3
    n = p.n_steps
    if p.trajectory in BUILTIN_TRAJECTORIES:
        t_in = (a + d) / v
        if p.trajectory == "ramp":
            t = np.linspace(0.0, t_in, n)
            z = a - v * t
        elif p.trajectory == "ramp_hold":
            t = np.linspace(0.0, t_in + p.hold_s, n)
            z = np.maximum(a - v * t, -d)
        else:
            t = np.linspace(0.0, 2 * t_in, n)
            z = a - v * np.minimum(t, 2 * t_in - t)
        return t, z
    path = ctx.resolve_path(p.trajectory)
    data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2, skiprows=_header_rows(path))
    if data.shape[1] != 2 or data.shape[0] < 2 or np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"trajectory file {path}: need >= 2 rows of 't_s,depth_mm' with increasing t_s")
    if np.any(data[:, 1] >= p.thickness_mm):
        raise ValueError(f"trajectory file {path}: depth_mm must stay < thickness_mm = {p.thickness_mm:g}")
    t = np.linspace(data[0, 0], data[-1, 0], n)
    return t - t[0], -np.interp(t, data[:, 0], data[:, 1]) * 1e-3


def _header_rows(path) -> int:
    with open(path, encoding="utf-8") as f:
        first = f.readline()
    try:
        [float(x) for x in first.split(",")]
        return 0
    except ValueError:
        return 1


def hertz_surface_displacement(r: np.ndarray, R: float, d: float) -> np.ndarray:
    """Downward surface displacement [m] of a half-space under a rigid sphere at depth d.

    Johnson, Contact Mechanics (1985), §3.4 eqs. 3.41-3.42: inside the contact radius
    a = sqrt(R d) the surface follows the sphere, u = d - r^2 / (2R); outside
    u = [(2a^2 - r^2) asin(a/r) + a sqrt(r^2 - a^2)] / (pi R).
    """
    r = np.asarray(r, dtype=float)
    if d <= 0:
        return np.zeros_like(r)
    a = math.sqrt(R * d)
    out = np.empty_like(r)
    inside = r <= a
    out[inside] = d - r[inside] ** 2 / (2 * R)
    ro = r[~inside]
    out[~inside] = ((2 * a * a - ro**2) * np.arcsin(a / ro) + a * np.sqrt(ro**2 - a * a)) / (math.pi * R)
    return out


def _disc_mesh(radius: float, n_r: int = 20, n_theta: int = 48) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polar grid on a disc: radii (N,), vertices (N, 3) at z = 0, triangles (M, 3) CCW from +z."""
    rs = radius * (np.arange(1, n_r + 1) / n_r) ** 1.5  # finer near the contact
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    rr = np.concatenate([[0.0], np.repeat(rs, n_theta)])
    tt = np.concatenate([[0.0], np.tile(th, n_r)])
    verts = np.stack([rr * np.cos(tt), rr * np.sin(tt), np.zeros_like(rr)], axis=1)
    tris = [[0, 1 + j, 1 + (j + 1) % n_theta] for j in range(n_theta)]
    for i in range(n_r - 1):
        a0, b0 = 1 + i * n_theta, 1 + (i + 1) * n_theta
        for j in range(n_theta):
            j1 = (j + 1) % n_theta
            tris.append([a0 + j, b0 + j, b0 + j1])
            tris.append([a0 + j, b0 + j1, a0 + j1])
    return rr, verts, np.asarray(tris, dtype=np.int64)


def _online_fit(z: np.ndarray, f: np.ndarray, p: HertzAnalyticParams) -> tuple[np.ndarray, np.ndarray]:
    """Sliding-window least-squares fit of (E [Pa], contact height z0 [m]) at every step.

    Model: f_i = E * g(z0 - z_i), g(d) = Hertz x Dimitriadis force at unit modulus.
    E enters linearly, so it is eliminated (variable projection: E*(z0) = <g,f>/<g,g>)
    and z0 is found by safeguarded Gauss-Newton on the reduced residual, warm-started
    from the previous step. Starts once the window holds 8 samples with f > 3 sigma of
    the noise (> 0 without noise); NaN before that.
    """
    R, h, nu = p.radius_mm * 1e-3, p.thickness_mm * 1e-3, p.nu
    max_step = 0.1e-3  # [m] per iteration; assumed: well under the 1-5 mm depths of interest

    def reduced(z0, zw, fw):
        gw = dimitriadis_force(1.0, nu, R, z0 - zw, h, p.bonded)
        gg = float(np.dot(gw, gw))
        E = float(np.dot(gw, fw)) / gg if gg > 0 else 0.0
        return fw - E * gw, E

    n, W = len(z), p.fit_window
    E_est = np.full(n, np.nan)
    z0_est = np.full(n, np.nan)
    thresh = 3.0 * p.noise_N if p.noise_N > 0 else 0.0
    z0 = None
    for k in range(n):
        lo = max(0, k - W + 1)
        zw, fw = z[lo : k + 1], f[lo : k + 1]
        loaded = fw > thresh
        if np.count_nonzero(loaded) < 8:
            continue
        if z0 is None:  # start at the first loaded sample
            z0 = float(zw[np.argmax(loaded)])
        r, E = reduced(z0, zw, fw)
        cost = float(np.dot(r, r))
        for _ in range(p.fit_iterations):
            r_p, _ = reduced(z0 + _FD_STEP, zw, fw)
            J = (r_p - r) / _FD_STEP
            jj = float(np.dot(J, J))
            if jj <= 0:
                break
            step = float(np.clip(-np.dot(J, r) / jj, -max_step, max_step))
            while abs(step) > 1e-12:  # backtrack until the cost does not grow
                r_new, E_new = reduced(z0 + step, zw, fw)
                c_new = float(np.dot(r_new, r_new))
                if c_new <= cost:
                    z0, r, E, cost = z0 + step, r_new, E_new, c_new
                    break
                step *= 0.5
        E_est[k], z0_est[k] = E, z0
    return E_est, z0_est


def run_hertz_analytic(p: HertzAnalyticParams, rng: np.random.Generator, ctx: TrialContext) -> TrialResult:
    E, nu, R, h = p.E_kpa * 1e3, p.nu, p.radius_mm * 1e-3, p.thickness_mm * 1e-3
    t, z_tip = _tip_trajectory(p, ctx)
    n = len(t)
    depth = np.clip(-z_tip, 0.0, None)
    f_true = dimitriadis_force(E, nu, R, depth, h, p.bonded)
    if p.diverge_at_step is not None and p.diverge_at_step < n:
        f_true[p.diverge_at_step] = np.nan
    ctx.check_finite("ground_truth/force", f_true)
    for k in (int(np.argmax(depth)),):
        ctx.check_bound("penetration", depth[k], h, "m", step=k)

    # Sensor: force on the probe in the phantom frame (tissue pushes it up, +z); torque
    # about the sphere centre is zero for a frictionless normal contact. Noise: white,
    # Gaussian, drawn in a fixed order from the trial's generator.
    force = np.zeros((n, 3))
    force[:, 2] = f_true
    force += rng.normal(0.0, p.noise_N, size=(n, 3)) if p.noise_N > 0 else 0.0
    torque = rng.normal(0.0, p.noise_Nm, size=(n, 3)) if p.noise_Nm > 0 else np.zeros((n, 3))
    centre = np.zeros((n, 3))
    centre[:, 2] = z_tip + R
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))

    res = TrialResult()
    rate = (n - 1) / t[-1] if t[-1] > 0 else float("nan")
    res.set_group_attrs(
        "ft/probe", sensor="ideal 6-axis F/T (analytic)", frame="phantom (z up, origin at the surface centre)",
        body="probe", noise_std_N=p.noise_N, noise_std_Nm=p.noise_Nm, rate_hz=rate,
        description="wrench exerted by the tissue on the probe",
    )
    res.add("ft/probe/time", t, "s")
    res.add("ft/probe/force", force, "N", columns="x,y,z")
    res.add("ft/probe/torque", torque, "N m", columns="x,y,z")
    res.set_group_attrs("poses/probe", frame="phantom", point="sphere centre", radius_m=R)
    res.add("poses/probe/time", t, "s")
    res.add("poses/probe/position", centre, "m", columns="x,y,z")
    res.add("poses/probe/quaternion", quat, "1", columns="w,x,y,z", description="probe -> phantom rotation")
    res.add("ground_truth/time", t, "s")
    res.add("ground_truth/force", f_true, "N", description="true normal contact force (Hertz x Dimitriadis)")
    res.add("ground_truth/depth", depth, "m", description="indentation depth of the sphere's tip")
    res.add("ground_truth/contact_radius", hertz_contact_radius(R, depth), "m")
    res.add("controller/time", t, "s")
    res.add("controller/tip_z_command", z_tip, "m", description=f"commanded tip height ({p.trajectory})")

    loaded = depth > 0
    g_all = dimitriadis_force(1.0, nu, R, depth, h, p.bonded)
    E_fit = float(np.dot(g_all, force[:, 2]) / np.dot(g_all, g_all)) if np.any(loaded) else float("nan")
    k_peak = int(np.argmax(depth))
    res.add_scalar("E_true", E, "Pa")
    res.add_scalar("E_fit", E_fit, "Pa")
    res.add_scalar("E_konstantinova_peak", float(hertz_stiffness_konstantinova(force[k_peak, 2], depth[k_peak], R, nu)), "Pa")
    res.add_scalar("peak_force", float(f_true.max()), "N")
    res.add_scalar("max_depth", float(depth.max()), "m")

    E_est = z0_est = None
    if p.online_fit:
        E_est, z0_est = _online_fit(z_tip, force[:, 2], p)
        res.add("estimator/time", t, "s")
        res.add("estimator/E", E_est, "Pa", allow_nan=True, description="online modulus estimate; NaN before contact")
        res.add("estimator/contact_z", z0_est, "m", allow_nan=True, description="online contact-height estimate")
        res.add_scalar("E_online_final", float(E_est[-1]), "Pa")

    if ctx.rerun.enabled:
        _log_rerun(ctx.rerun, p, t, z_tip, depth, force, torque, f_true, E_est)
    return res


def _log_rerun(rec, p: HertzAnalyticParams, t, z_tip, depth, force, torque, f_true, E_est) -> None:
    R, h = p.radius_mm * 1e-3, p.thickness_mm * 1e-3
    rec.log_box("world/phantom/base", [0.0, 0.0, -h / 2], [_DRAW_HALF_WIDTH, _DRAW_HALF_WIDTH, h / 2], static=True)
    rec.log_sphere("world/probe/sphere", R, static=True)
    centre = np.zeros((len(t), 3))
    centre[:, 2] = z_tip + R
    rec.log_transforms("world/probe", t, centre)
    rec.log_scalars("sensors/ft/probe/force", t, force)
    rec.log_scalars("sensors/ft/probe/torque", t, torque)
    rec.log_scalars("ground_truth/force", t, f_true)
    rec.log_scalars("ground_truth/depth", t, depth)
    rec.log_scalars("controller/tip_z_command", t, z_tip)
    if E_est is not None:
        rec.log_scalars("estimator/E", t, E_est)
    rr_, verts, tris = _disc_mesh(_DRAW_HALF_WIDTH)
    # about 25 surface frames per trial keep .rrd files small
    for k in np.unique(np.linspace(0, len(t) - 1, 25).astype(int)):
        v = verts.copy()
        v[:, 2] = -hertz_surface_displacement(rr_, R, float(depth[k]))
        rec.set_time(float(t[k]))
        rec.log_mesh("world/phantom/surface", v, tris)


def _estimate_s(p: HertzAnalyticParams) -> float:
    # Measured on the development machine (2-core VM, numpy 2.4): ~15 ms per trial of
    # overhead + ~1 us per sample; the online fit ~55 us per sample and iteration.
    s = 0.015 + 1e-6 * p.n_steps
    if p.online_fit:
        s += 55e-6 * p.n_steps * p.fit_iterations
    return s


def _estimate_bytes(p: HertzAnalyticParams, record) -> float:
    # float64 columns per sample by group; ~0.7 of raw after shuffle+gzip on noisy data
    # (assumed: ratio measured on smooth/noisy ramps varies 0.2-0.9).
    cols = {"ft": 7, "poses": 8, "ground_truth": 4, "controller": 2, "estimator": 3 if p.online_fit else 0}
    raw = sum(c for g, c in cols.items() if record.keeps(g + "/x")) * 8 * p.n_steps
    return 20e3 + (0.7 if record.compression != "none" else 1.0) * raw


register_trial_kind(
    "hertz_analytic",
    HertzAnalyticParams,
    run_hertz_analytic,
    estimate_s=_estimate_s,
    estimate_bytes=_estimate_bytes,
    description="rigid sphere into a bonded elastic layer, Hertz x Dimitriadis + seeded sensor noise",
)
