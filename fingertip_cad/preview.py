"""preview.png: assembly view, exploded view and the contact body's named patches (matplotlib)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from tacbase.atomic_output import atomic_write_bytes  # noqa: E402

from .assembly import Build  # noqa: E402
from .mesh_checks import to_trimesh  # noqa: E402

COLORS = {
    "contact_body": (0.95, 0.55, 0.25),
    "sensor_seat": (0.62, 0.64, 0.68),
    "side_panel_left": (0.35, 0.55, 0.85),
    "side_panel_right": (0.35, 0.55, 0.85),
    "clamp_a": (0.40, 0.42, 0.46),
    "clamp_b": (0.30, 0.32, 0.36),
    "sensor": (0.85, 0.85, 0.80),
    "jaw": (0.15, 0.15, 0.15),
}
PATCH_COLORS = {
    "fingertip": (0.85, 0.15, 0.15),
    "fingerpad": (0.15, 0.65, 0.25),
    "sensor_face": (0.95, 0.80, 0.10),
    "clamp_support": (0.55, 0.25, 0.75),
    "panel_left": (0.25, 0.55, 0.90),
    "panel_right": (0.25, 0.55, 0.90),
}
_LIGHT = np.array([0.4, -0.5, 0.8]) / np.linalg.norm([0.4, -0.5, 0.8])


def _shaded_rgba(tri: np.ndarray, rgb: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Lambert-shaded RGBA (n,4) for triangles (n,3,3) with base colours (n,3) and alphas (n,)."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    k = 0.35 + 0.65 * np.clip(n @ _LIGHT, 0.0, 1.0)
    return np.column_stack([np.clip(rgb * k[:, None], 0, 1), alpha])


def _draw(ax, items) -> None:
    """One Poly3DCollection for everything, so matplotlib depth-sorts triangles across parts.

    items: iterable of (vertices (V,3), faces (F,3), rgb (3,) or (F,3), alpha)."""
    tris, cols = [], []
    for v, f, rgb, alpha in items:
        tri = np.asarray(v)[np.asarray(f)]
        rgb = np.broadcast_to(np.asarray(rgb, float), (len(tri), 3))
        tris.append(tri)
        cols.append(_shaded_rgba(tri, rgb, np.full(len(tri), alpha)))
    tri = np.concatenate(tris)
    fc = np.concatenate(cols)
    # edges drawn in the face colour hide the anti-aliasing seams between coplanar triangles; not on
    # translucent faces, where overlapping edges would show as lines
    ec = fc.copy()
    ec[fc[:, 3] < 1.0, 3] = 0.0
    ax.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors=ec, linewidths=0.15))


def _display_mesh(solid, edge_mm: float):
    """Refined copy for display only: small triangles depth-sort far better than long fan slivers."""
    return to_trimesh(solid.refine_to_length(edge_mm))


def _frame(ax, lo, hi, title: str, elev: float, azim: float) -> None:
    c = (lo + hi) / 2
    r = (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm] (distal)")
    ax.set_zlabel("z [mm] (sensor axis)")
    ax.set_title(title, fontsize=10)


def _section(ax, solids: dict, explain: str) -> None:
    """Mid-plane section x = 0 (y right = distal, z up = sensor axis) of every solid."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    to_yzx = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    for name, solid in solids.items():
        polys = solid.transform(to_yzx).slice(0.0).to_polygons()
        if not polys:
            continue
        verts, codes = [], []
        for poly in polys:
            poly = np.asarray(poly)
            verts.extend(poly.tolist() + [poly[0].tolist()])
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(poly) - 1) + [MplPath.CLOSEPOLY])
        ax.add_patch(PathPatch(MplPath(verts, codes), facecolor=COLORS[name], edgecolor="k", lw=0.6,
                               alpha=0.9, label=name))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.set_xlabel("y [mm] (distal)")
    ax.set_ylabel("z [mm] (sensor axis)")
    ax.set_title("section x = 0 " + explain, fontsize=10)
    ax.legend(fontsize=7, loc="lower right", ncol=2)


def _patch_view(ax, b: Build, elev: float, azim: float, title: str) -> None:
    body = b.meshes["contact_body"]
    cols = np.tile(np.array(COLORS["contact_body"]) * 0.95, (len(body.faces), 1))
    for name, p in b.patches.items():
        cols[p.triangles] = PATCH_COLORS.get(name, (0.5, 0.5, 0.5))
    v = np.asarray(body.vertices)
    _draw(ax, [(v, body.faces, cols, 1.0)])
    _frame(ax, v.min(0), v.max(0), title, elev, azim)
    for p in b.patches.values():
        ax.quiver(*p.centroid_mm, *(5 * p.normal), color="k", lw=1.2, arrow_length_ratio=0.25)


def _text_panel(ax, b: Build) -> None:
    ax.axis("off")
    lines = ["part               volume   min wall  genus",
             "                   [mm^3]   [mm]"]
    for name in ("contact_body", "sensor_seat", "side_panel_left", "side_panel_right", "clamp_a", "clamp_b"):
        r = b.reports[name]
        lines.append(f"{name:17s} {r.volume_mm3:8.0f}  {r.min_wall_mm:7.2f}  {r.genus:4d}")
    lines += ["", "patch          area    centroid [mm]          normal"]
    for name, p in b.patches.items():
        c, n = p.centroid_mm, p.normal
        lines.append(f"{name:13s} {p.area_mm2:6.1f}  ({c[0]:5.1f},{c[1]:5.1f},{c[2]:5.1f})  "
                     f"({n[0]:+.2f},{n[1]:+.2f},{n[2]:+.2f})")
    m = b.measurements
    worst = max(v for k, v in m.items() if k.startswith("interference_mm3."))
    lines += ["", f"max interference volume (28 pairs): {worst:.1e} mm^3",
              f"measured panel gap: {m['panel_gap_mm.left']:.3f} / {m['panel_gap_mm.right']:.3f} mm",
              f"clamp bolts: 4x {b.design.clamp.bolt} x {b.layout.recommended_bolt_length_mm:g} mm + nuts",
              f"checks: {sum(b.checks.values())}/{len(b.checks)} pass",
              "", "frame: origin = sensor face centre, +z = sensor axis,", "+y = distal, x = lateral; mm"]
    ax.text(0.0, 1.0, "\n".join(lines), family="monospace", fontsize=8.5, va="top", transform=ax.transAxes)


def render_preview(b: Build, path: Path, dpi: int = 100) -> None:
    """Assembly, exploded view, mid-plane section, contact-body patches from above and below, key numbers."""
    edge = 4.0
    everything = {**b.solids, **b.references}
    meshes = {name: _display_mesh(s, edge) for name, s in everything.items()}
    explode = {
        "contact_body": (0, 0, 16), "sensor": (0, 0, 8), "sensor_seat": (0, 0, 0),
        "side_panel_left": (-16, 0, 0), "side_panel_right": (16, 0, 0),
        "clamp_a": (0, 0, -10), "jaw": (0, 0, -20), "clamp_b": (0, 0, -30),
    }
    alphas = {"side_panel_left": 0.3, "side_panel_right": 0.3}
    fig = plt.figure(figsize=(19, 12))
    ax_as = fig.add_subplot(2, 3, 1, projection="3d")
    ax_ex = fig.add_subplot(2, 3, 2, projection="3d")
    ax_se = fig.add_subplot(2, 3, 3)
    ax_up = fig.add_subplot(2, 3, 4, projection="3d")
    ax_dn = fig.add_subplot(2, 3, 5, projection="3d")
    ax_tx = fig.add_subplot(2, 3, 6)
    for ax, offsets, title in ((ax_as, None, "assembly (side panels translucent)"), (ax_ex, explode, "exploded")):
        items, lo, hi = [], np.full(3, np.inf), np.full(3, -np.inf)
        for name, m in meshes.items():
            v = np.asarray(m.vertices) + (np.asarray(offsets[name], float) if offsets else 0.0)
            items.append((v, m.faces, COLORS[name], alphas.get(name, 1.0)))
            lo, hi = np.minimum(lo, v.min(0)), np.maximum(hi, v.max(0))
        _draw(ax, items)
        _frame(ax, lo, hi, title, 24, -60)
        if offsets:
            for name, off in offsets.items():
                v = np.asarray(meshes[name].vertices) + off
                ax.text(v[:, 0].max() + 1, v[:, 1].mean(), v[:, 2].mean(), name, fontsize=7, zorder=10)
    order = ["jaw", "clamp_b", "clamp_a", "sensor_seat", "sensor", "contact_body"]
    _section(ax_se, {n: everything[n] for n in order}, "(through the cable slot)")
    _patch_view(ax_up, b, 28, 50, "contact body patches, from above/distal")
    _patch_view(ax_dn, b, -30, -50, "contact body patches, from below")
    handles = [plt.Rectangle((0, 0), 1, 1, color=PATCH_COLORS[n]) for n in b.patches]
    ax_dn.legend(handles, list(b.patches), loc="upper left", fontsize=8,
                 title="arrows: mean outward normal", title_fontsize=8)
    _text_panel(ax_tx, b)
    d, L = b.design, b.layout
    fig.suptitle(
        f"TacMamba fingertip module -- gripper {d.gripper.name}, sensor {d.sensor.name}; contact body "
        f"{d.body.width_mm:g} x {L.body_front_y - L.body_back_y:g} x {L.pad_top_z - L.seat_top_z:g} mm "
        f"({d.body.process}); panel gap {d.panels.clearance_gap_mm:g} mm",
        fontsize=13,
    )
    # fixed margins: tight_layout would draw every 3-D axis once more just to measure it
    fig.subplots_adjust(left=0.02, right=0.98, top=0.93, bottom=0.04, wspace=0.12, hspace=0.1)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
