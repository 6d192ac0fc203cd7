"""`palpsim bench contact`: wall time per coupled 1 ms physics step (MuJoCo + FE contact)
during a held indentation with a 22.3 Hz lateral modulation (seed 001 palpation motion).

The minimal scene's carriage indents the seed 001 silicone (RTV6166, viscoelastic,
friction mu) and then, holding the depth, moves laterally as x(t) = A sin(2 pi f t)
(2 mm range at 22.3 Hz: Konstantinova et al. 2017). Reported: median / p90 step time,
mean active contact nodes, contact-solver passes, lateral force range and the mesh used.
Wall time counts waiting for a busy CPU; the thread CPU time per step does not, so it is
the figure to compare between machines. The timed steps run as ``--repeats`` consecutive
blocks of ``--steps`` (after the untimed ramp and settling, which also compile and warm the
kernels): the headline median is the median of the blocks' medians, with the best block and
the spread beside it; the active nodes, passes and force range are over all timed steps.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..errors import check_range
from ._table import emit, print_table


def add_arguments(parser: argparse.ArgumentParser, command: str = "contact") -> None:
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--depth-mm", type=float, default=3.0, help="held indentation [mm] (default 3)")
    parser.add_argument("--mesh-size-mm", type=float, default=1.5, help="local element size [mm] (default 1.5)")
    parser.add_argument("--friction", type=float, default=0.5, help="Coulomb mu [-] (default 0.5, assumed)")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per run (default 300)")
    parser.add_argument("--repeats", type=int, default=5,
                        help="timed runs of --steps steps, back to back on the same motion (default 5); "
                             "the median step time is the median of the runs' medians")
    parser.add_argument("--amplitude-mm", type=float, default=1.0, help="lateral amplitude [mm] (2 mm range)")
    parser.add_argument("--frequency-hz", type=float, default=22.3, help="lateral frequency [Hz]")
    parser.add_argument("--geometry", choices=["reference", "current"], default="reference",
                        help="contact geometry (ContactOptions.geometry; default reference)")


def run(args) -> int:
    from ..minimal_scene import build_minimal_indentation
    from ..sim import Simulation
    from ..tissue.phantom import ContactOptions
    from ..tissue.spec import MeshSpec, PhantomSpec

    d = check_range("--depth-mm", args.depth_mm, 0.0, 6.0, lo_inclusive=False, unit="mm") * 1e-3
    h = check_range("--mesh-size-mm", args.mesh_size_mm, 0.3, 5.0, unit="mm") * 1e-3
    mu = check_range("--friction", args.friction, 0.0, 2.0)
    n = int(check_range("--steps", args.steps, 10, 1e6))
    runs = int(check_range("--repeats", getattr(args, "repeats", 1), 1, 100))
    A = check_range("--amplitude-mm", args.amplitude_mm, 0.0, 3.0, unit="mm") * 1e-3
    fr = check_range("--frequency-hz", args.frequency_hz, 0.0, 200.0, unit="Hz")
    ph = PhantomSpec(shape="box", size_x=0.06, size_y=0.06, thickness=0.030, material="rtv6166")
    mesh = MeshSpec(size_local=h, local_radius=6e-3, contact_radius=6e-3)
    scene = build_minimal_indentation(ph, probe_radius=0.004)
    t_build = time.perf_counter()
    sim = Simulation(scene, mesh=mesh, contact=ContactOptions(friction=mu, viscoelastic=True, geometry=args.geometry))
    t_build = time.perf_counter() - t_build
    xi, zi = scene.model.actuator("probe_x").id, scene.model.actuator("probe_z").id
    for k in range(200):  # 0.2 s ramp to depth, then settle
        sim.data.ctrl[zi] = -d * (k + 1) / 200
        sim.step()
    sim.step(50)
    from ._timing import cpu_counters, steal_pct

    times, cpu, nact, passes, fx = [], [], [], [], []
    t0, ticks = sim.time, cpu_counters()
    for _ in range(runs * n):  # the runs are consecutive blocks of n steps of one motion
        sim.data.ctrl[xi] = A * np.sin(2 * np.pi * fr * (sim.time - t0))
        s, c = time.perf_counter(), time.thread_time()
        r = sim.step()
        times.append(time.perf_counter() - s)
        cpu.append(time.thread_time() - c)
        nact.append(r.n_active)
        passes.append(r.iterations)
        fx.append(r.force_on_probe[0])
    steal = steal_pct(ticks, cpu_counters())
    t = np.array(times)
    block = np.median(t.reshape(runs, n), axis=1)  # each run's median step time
    block_cpu = np.median(np.array(cpu).reshape(runs, n), axis=1)
    med = float(np.median(block))
    out = {
        "median_step_s": med, "p90_step_s": float(np.percentile(t, 90)),
        "median_step_cpu_s": float(np.median(block_cpu)), "load_avg_1min": _loadavg(),
        "realtime_factor": float(sim.dt / med), "physics_dt_s": sim.dt, "steps": n,
        "runs": runs, "median_step_s_best": float(block.min()),
        "spread": float((block.max() - block.min()) / med) if med > 0 else 0.0,
        "median_step_s_runs": [float(b) for b in block],
        "mesh_size_m": h, "n_contact_nodes": int(sim.phantom.nc), "mean_active_nodes": float(np.mean(nact)),
        "mean_passes": float(np.mean(passes)), "depth_m": d, "friction": mu,
        "lateral_force_range_N": [float(min(fx)), float(max(fx))], "fe_build_s": t_build,
        "geometry": args.geometry, "steal_pct": steal,
    }

    def table(o):
        print_table(["quantity", "value"], [
            ["median step ms (wall; median of the runs)", o["median_step_s"] * 1e3],
            ["best run's median step ms", o["median_step_s_best"] * 1e3],
            ["runs x steps", f"{o['runs']} x {o['steps']}"], ["spread of the runs", o["spread"]],
            ["p90 step ms (wall)", o["p90_step_s"] * 1e3],
            ["median step ms (thread CPU)", o["median_step_cpu_s"] * 1e3], ["load average 1 min", o["load_avg_1min"]],
            ["host steal % (timed steps)", "n/a" if o["steal_pct"] is None else round(o["steal_pct"], 1)],
            ["real-time factor", o["realtime_factor"]], ["mesh size mm", o["mesh_size_m"] * 1e3],
            ["contact nodes", o["n_contact_nodes"]], ["mean active nodes", o["mean_active_nodes"]],
            ["mean solver passes", o["mean_passes"]], ["held depth mm", o["depth_m"] * 1e3],
            ["friction mu", o["friction"]], ["Fx min N", o["lateral_force_range_N"][0]],
            ["Fx max N", o["lateral_force_range_N"][1]], ["contact geometry", o["geometry"]],
        ])

    emit(out, args.json, table)
    return 0


def _loadavg() -> float:
    """1-minute load average (wall times on a loaded machine are inflated; see CPU time)."""
    try:
        import os

        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return float("nan")
