"""Figure of the kidney-like mesh phantom (README, docs/mesh_phantoms.md).

    python examples/mesh_phantom_figure.py [--out docs/figures/mesh_phantom.png]

Left: the FE top surface of models/phantom_kidney indented 3 mm along the surface normal
at x = +15 mm (over the lobulated nodule, drawn in red), coloured by the displacement;
the arrows are the two sites' normals. Right: force along the normal vs indentation at
that site and at the nodule-free site x = -15 mm (frictionless, elastic; SurfacePhantom,
no MuJoCo). FE operators are built on first use (about 20 s per site) and cached.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from palpsim.tissue.spec import MeshSpec, kidney_phantom
from palpsim.tissue.surface_phantom import SurfacePhantom
from palpsim.tissue.types import SphereProbe

R = 4e-3  # [m] the seed 001 indenter radius (models/probe_sphere8mm)
SITES = {"over the nodule (x = +15 mm)": (0.015, 0.0), "no nodule (x = -15 mm)": (-0.015, 0.0)}
DEPTHS = np.linspace(0.25e-3, 3e-3, 12)  # [m]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/mesh_phantom.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ph = kidney_phantom()
    curves, shown = {}, None
    for label, site in SITES.items():
        ms = MeshSpec(size_local=1.5e-3, size_far=6e-3, local_radius=6e-3, contact_radius=6e-3, sites=(site,))
        sp = SurfacePhantom(ph, SphereProbe(R), ms)
        s, n = sp.site_points[0], sp.site_normals[0]
        f = [float(sp.step(s + n * (R - d)).force_on_probe @ n) for d in DEPTHS]
        curves[label] = (np.array(f), s, n)
        if shown is None:
            shown = sp.surface()
    fig = plt.figure(figsize=(11, 4.6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    v = shown.vertices * 1e3
    disp = np.linalg.norm(shown.vertices - shown.reference, axis=1) * 1e3
    tri = shown.triangles
    col = disp[tri].mean(axis=1)
    from matplotlib import cm, colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    norm = colors.Normalize(0.0, max(float(col.max()), 1e-9))
    body = Poly3DCollection(v[tri], facecolors=cm.viridis(norm(col)), linewidths=0, alpha=0.55)
    ax.add_collection3d(body)
    for s in ph.geometry.nodule_surfaces:
        w = s.vertices * 1e3
        ax.add_collection3d(Poly3DCollection(w[s.faces], facecolors="tab:red", linewidths=0, alpha=0.9))
    for _, s, n in curves.values():
        p = s * 1e3
        ax.quiver(*p, *(n * 8), color="k", linewidth=1.5)
    ax.set_xlim(v[:, 0].min(), v[:, 0].max())
    ax.set_ylim(v[:, 1].min(), v[:, 1].max())
    ax.set_zlim(v[:, 2].min(), 8)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]", labelpad=2)
    ax.set_box_aspect((np.ptp(v[:, 0]), np.ptp(v[:, 1]), 1.5 * (8 - v[:, 2].min())))
    ax.view_init(elev=48, azim=-70)
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, shrink=0.6, pad=0.1,
                 label="|u| [mm], 3 mm along the normal at x = +15 mm")
    ax.set_title("kidney-like mesh phantom, lobulated nodule (red)")
    ax2 = fig.add_subplot(1, 2, 2)
    for label, (f, s, n) in curves.items():
        tilt = np.degrees(np.arccos(n[2]))
        ax2.plot(DEPTHS * 1e3, f, "o-", label=f"{label}, normal tilted {tilt:.0f} deg")
    ax2.set_xlabel("indentation along the surface normal [mm]")
    ax2.set_ylabel("force along the normal [N]")
    ax2.grid(alpha=0.3)
    ax2.legend()
    ax2.set_title("8 mm sphere, RTV6166 body, RTV615 nodule (FE, frictionless)")
    fig.tight_layout()
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    for label, (f, _, _) in curves.items():
        print(f"{label}: F(3 mm) = {f[-1]:.4f} N")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
