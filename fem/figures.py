"""Matplotlib figures of the load study: pressure-load curves and field images (paper Fig. 2b/2c)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.tri as mtri  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from tacbase.atomic_output import atomic_write_with  # noqa: E402

from .boundary_patches import boundary_facet_geometry  # noqa: E402
from .load_study import StudyResult  # noqa: E402

_COLORS = {"fingertip": "tab:red", "fingerpad": "tab:green"}


def _save(fig, path: Path) -> None:
    atomic_write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)


def pressure_load(result: StudyResult, path: Path) -> None:
    """Sensor pressure (mean and 95th percentile) against applied load, both load and contact modes."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    keys = [("sensor_pressure_mean_kPa", "mean = force / area"), ("sensor_pressure_p95_kPa", "95th percentile"),
            ("sensor_pressure_peak_kPa", "peak (edge singularity; does not converge)")]
    for ax, (key, title) in zip(axes, keys):
        for (lm, cm), s in result.series.items():
            slope, icpt, r2 = s.fit(key)
            style = "-o" if cm == "unilateral" else "--s"
            ax.plot(s.loads_N, getattr(s, key), style, color=_COLORS.get(lm, "k"), ms=4,
                    mfc="none" if cm == "bonded" else None,
                    label=f"{lm}, {cm}: {slope:.1f} kPa/N, R$^2$={r2:.4f}")
        ax.set_xlabel("applied load [N]")
        ax.set_ylabel("sensor-face contact pressure [kPa]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Sensor pressure vs load -- {result.material.name} (E = {result.material.E_MPa:g} MPa, "
                 f"nu = {result.material.nu:g}), {result.model.formulation}")
    fig.tight_layout()
    _save(fig, path)


def _surface(result: StudyResult):
    mesh = result.patched.mesh
    bf, _, _, _ = boundary_facet_geometry(mesh)
    tris = mesh.facets[:, bf].T
    owner = mesh.f2t[0, bf]
    return tris, owner


def _axes3d(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm] (distal)")
    ax.set_zlabel("z [mm] (sensor axis)")
    ax.view_init(elev=22, azim=-55)


def field_images(result: StudyResult, out_dir: Path, contact: str) -> dict[str, Path]:
    """Write deformation.png, von_mises.png and sensor_pressure.png at the largest load."""
    F = float(result.config.loads_N[-1])
    mesh = result.patched.mesh
    pts = mesh.p.T
    tris, owner = _surface(result)
    modes = [lm for lm, cm in result.series if cm == contact]
    paths = {}

    # total deformation on the deformed surface (scaled so the largest motion is 10 % of the size)
    fig = plt.figure(figsize=(6.2 * len(modes), 5.4))
    size = np.ptp(pts, axis=0).max()
    for i, lm in enumerate(modes):
        f = result.fields[(lm, contact, F)]
        u = f["displacement_mm"].astype(float)
        mag = np.linalg.norm(u, axis=1)
        scale = 0.1 * size / max(mag.max(), 1e-12)
        ax = fig.add_subplot(1, len(modes), i + 1, projection="3d")
        defo = pts + scale * u
        col = Poly3DCollection(defo[tris], cmap="viridis", edgecolor="none")
        col.set_array(mag[tris].mean(axis=1))
        ax.add_collection3d(col)
        _axes3d(ax, defo)
        fig.colorbar(col, ax=ax, shrink=0.6, label="|u| [mm]")
        ax.set_title(f"{lm} {F:g} N ({contact}): total deformation\nmax {mag.max():.3f} mm, shown x{scale:.1f}")
    fig.tight_layout()
    paths["deformation"] = out_dir / "deformation.png"
    _save(fig, paths["deformation"])

    # von Mises (element mean of the tet owning each boundary facet), log colour scale
    fig = plt.figure(figsize=(6.2 * len(modes), 5.4))
    for i, lm in enumerate(modes):
        vm = result.fields[(lm, contact, F)]["von_mises_kPa"].astype(float)
        ax = fig.add_subplot(1, len(modes), i + 1, projection="3d")
        vals = np.maximum(vm[owner], 1e-3)
        col = Poly3DCollection(pts[tris], cmap="inferno", edgecolor="none",
                               norm=matplotlib.colors.LogNorm(vmin=max(vals.min(), vals.max() * 1e-3),
                                                              vmax=vals.max()))
        col.set_array(vals)
        ax.add_collection3d(col)
        _axes3d(ax, pts)
        fig.colorbar(col, ax=ax, shrink=0.6, label="von Mises [kPa] (element mean)")
        ax.set_title(f"{lm} {F:g} N ({contact}): von Mises stress\nmax element mean {vm.max():.0f} kPa")
    fig.tight_layout()
    paths["von_mises"] = out_dir / "von_mises.png"
    _save(fig, paths["von_mises"])

    # sensor-face pressure, seen along the sensor axis
    sensor = result.sensor
    facets = result.model.patch_facets(sensor.patch)
    stris = mesh.facets[:, facets].T
    n = sensor.normal
    e1 = np.cross(n, [0, 1, 0] if abs(n[1]) < 0.9 else [1, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    fig, axes = plt.subplots(1, len(modes), figsize=(5.6 * len(modes), 4.8))
    axes = np.atleast_1d(axes)
    for ax, lm in zip(axes, modes):
        p = result.fields[(lm, contact, F)]["sensor_pressure_kPa"].astype(float)
        tri = mtri.Triangulation(pts @ e1, pts @ e2, stris)
        lim = np.abs(p[np.unique(stris)]).max()
        tc = ax.tripcolor(tri, p, shading="gouraud", cmap="coolwarm", vmin=-lim, vmax=lim)
        ax.triplot(tri, lw=0.2, color="k", alpha=0.3)
        ax.set_aspect("equal")
        used = np.unique(stris)
        u1, u2 = pts[used] @ e1, pts[used] @ e2
        pad = 0.08 * max(np.ptp(u1), np.ptp(u2))
        ax.set_xlim(u1.min() - pad, u1.max() + pad)
        ax.set_ylim(u2.min() - pad, u2.max() + pad)
        s = result.series[(lm, contact)]
        ax.set_title(f"{lm} {F:g} N ({contact})\nmean {s.sensor_pressure_mean_kPa[-1]:.0f}, "
                     f"p95 {s.sensor_pressure_p95_kPa[-1]:.0f}, peak {s.sensor_pressure_peak_kPa[-1]:.0f} kPa")
        ax.set_xlabel(f"along ({e1[0]:+.2f}, {e1[1]:+.2f}, {e1[2]:+.2f}) [mm]")
        ax.set_ylabel(f"along ({e2[0]:+.2f}, {e2[1]:+.2f}, {e2[2]:+.2f}) [mm]")
        fig.colorbar(tc, ax=ax, label="contact pressure [kPa] (compression > 0)")
    fig.suptitle("sensor-face contact pressure, seen from the sensor (vertex values of the recovered field)")
    fig.tight_layout()
    paths["sensor_pressure"] = out_dir / "sensor_pressure.png"
    _save(fig, paths["sensor_pressure"])
    return paths
