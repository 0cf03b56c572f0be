"""Verification: patch test, volume, cantilever vs Timoshenko, E-independence, pressure recovery,
equilibrium, unilateral contact KKT and linearity -- on boxes built here (patches by face normal)."""

import numpy as np
import pytest
import trimesh

from fem.boundary_patches import transfer_patches
from fem.elastic_model import ElasticModel
from fem.errors import PatchError
from fem.materials import Material
from fem.sensor_contact import SensorContact
from fem.sensor_pressure import SensorFace
from fem.surface_model import validated_surface
from fem.tet_mesher import MeshSettings, tetrahedralize
from fem.verification import (
    box_surface,
    cantilever_vs_timoshenko,
    modulus_independence,
    patch_test,
    volume_conservation,
)

NORMALS = {"sensor_face": (0, 0, -1), "top": (0, 0, 1), "xplus": (1, 0, 0), "xminus": (-1, 0, 0)}


@pytest.fixture(scope="module")
def block():
    surf = box_surface((12.0, 8.0, 4.0), NORMALS)
    tet = tetrahedralize(surf.vertices_mm, surf.faces, MeshSettings(edge_length_mm=2.0))
    return surf, transfer_patches(surf, tet, required=tuple(NORMALS))


def test_patches_reach_the_tet_mesh(block):
    surf, pm = block
    for name in NORMALS:
        assert pm.patch_area_mm2[name] == pytest.approx(pm.cad_patch_area_mm2[name], rel=0.02)


@pytest.mark.parametrize("formulation,nu", [("P2", 0.3), ("P2P1", 0.4999)])
def test_patch_test_and_volume(block, formulation, nu):
    surf, pm = block
    model = ElasticModel(pm, Material("m", 10.0, nu), formulation=formulation)
    r = patch_test(model)
    assert r["interior_nodes"] > 0
    assert r["displacement_error"] < 1e-9
    assert r["von_mises_spread"] < 1e-7
    v = volume_conservation(pm, surf)
    assert v["n_inverted"] == 0
    assert v["relative_difference"] < 2e-3
    assert np.sum(model.basis_u.dx) == pytest.approx(v["tet_volume_mm3"], rel=1e-12)


def test_cantilever_within_two_percent_of_timoshenko():
    r = cantilever_vs_timoshenko(edge_length_mm=1.33)
    assert r["formulation"] == "P2"
    assert abs(r["ratio"] - 1.0) < 0.02


def test_bonded_stress_and_pressure_independent_of_E(block):
    _, pm = block
    r = modulus_independence(pm, Material("m", 5.0, 0.45), "xplus", "sensor_face", ("top",))
    assert r["pressure_rel_diff"] < 1e-8
    assert r["von_mises_rel_diff"] < 1e-8
    assert r["displacement_scaling_error"] < 1e-8


def test_pressure_recovery_is_exact_for_uniform_compression(block):
    """nu = 0 block, bonded bottom, uniform top pressure: the exact stress is uniform sigma_zz = -p,
    which P2 reproduces; the recovered field must equal p everywhere, including P2 vertices (whose
    raw nodal reactions are ~0 and would give a wrong answer if divided by a nodal area)."""
    _, pm = block
    model = ElasticModel(pm, Material("m", 10.0, 0.0))
    sensor = SensorFace(model)
    contact = SensorContact(model, sensor, np.zeros(0, dtype=np.int64))
    F = 4.0
    res = contact.solve(model.traction_load("top", F), "bonded")
    pr = sensor.recover(res.solution)
    p_exact = F / model.patch_area_mm2("top")
    assert np.abs(pr.nodal_MPa - p_exact).max() / p_exact < 1e-8
    assert pr.mean_MPa == pytest.approx(p_exact, rel=1e-9)
    assert pr.field_force_N == pytest.approx(F, rel=1e-9)
    vertex = sensor.nodes < model.patched.mesh.p.shape[1]
    r_n = -sensor.normal_reaction(res.solution)
    assert np.abs(r_n[vertex]).max() < 1e-6 * np.abs(r_n).max()  # P2 vertex reactions vanish
    assert model.equilibrium_error(res.solution) < 1e-10


@pytest.fixture(scope="module")
def pad_block():
    """Box whose sensor face is a central pad of the bottom, away from the clamped -x end."""
    box = trimesh.creation.box((12.0, 8.0, 4.0))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=1.0)
    mesh = trimesh.Trimesh(v, f, process=False)
    n, c = mesh.face_normals, mesh.triangles_center
    patches = {"sensor_face": np.flatnonzero((n[:, 2] < -0.99) & (np.abs(c[:, 0]) < 3) & (np.abs(c[:, 1]) < 2.5)),
               "xplus": np.flatnonzero(n[:, 0] > 0.99), "xminus": np.flatnonzero(n[:, 0] < -0.99)}
    surf = validated_surface(mesh.vertices, mesh.faces, patches, source="pad block")
    tet = tetrahedralize(surf.vertices_mm, surf.faces, MeshSettings(edge_length_mm=1.5))
    return transfer_patches(surf, tet, required=tuple(patches))


def test_supports_touching_the_sensor_face_are_refused(block):
    _, pm = block
    model = ElasticModel(pm, Material("m", 20.0, 0.3))
    with pytest.raises(PatchError, match="share"):
        SensorContact(model, SensorFace(model), model.patch_dofs("xminus"))


def test_unilateral_contact_satisfies_kkt_and_is_linear_in_load(pad_block):
    pm = pad_block
    model = ElasticModel(pm, Material("m", 20.0, 0.45))
    sensor = SensorFace(model)
    contact = SensorContact(model, sensor, model.patch_dofs("xminus"))
    unit = model.traction_load("xplus", 1.0, np.array([-1.0, 0.0, -1.0]))
    bonded = sensor.recover(contact.solve(10.0 * unit, "bonded").solution)
    assert bonded.tension_area_fraction > 0.0  # a bonded face pulls somewhere under this load
    loads, means, active = np.arange(1.0, 11.0), [], None
    for F in loads:
        res = contact.solve(F * unit, "unilateral", active0=active)
        active = res.active
        lam = res.multipliers_N
        gap = contact.Bc @ res.solution.x[: model.n_u]
        assert lam.min() >= -1e-9 * lam.max()  # no pulling multiplier
        assert gap.max() <= 1e-8 * np.abs(gap).max() + 1e-14  # no penetration
        assert 0 < res.active.mean() < 1  # part of the face lifts off
        pr = sensor.recover(res.solution)
        assert pr.tension_area_fraction == 0.0
        assert pr.field_force_N == pytest.approx(pr.force_N, rel=1e-8)
        assert model.equilibrium_error(res.solution) < 1e-6
        means.append(pr.mean_MPa)
    slope, icpt = np.polyfit(loads, means, 1)
    pred = slope * loads + icpt
    r2 = 1 - np.sum((means - pred) ** 2) / np.sum((means - np.mean(means)) ** 2)
    assert r2 >= 0.99
    assert means[-1] == pytest.approx(10.0 * means[0], rel=1e-6)  # positively homogeneous
    assert model.timings.n_factorisations == 2  # bonded + clamp-only, re-used for every load


@pytest.mark.parametrize("formulation,nu", [("P2", 0.3), ("P2P1", 0.4999)])
def test_superlu_and_pardiso_agree(block, formulation, nu):
    pytest.importorskip("pypardiso")
    _, pm = block
    fields = []
    for solver in ("superlu", "pardiso"):
        model = ElasticModel(pm, Material("m", 10.0, nu), formulation=formulation, solver=solver)
        sensor = SensorFace(model)
        res = SensorContact(model, sensor, model.patch_dofs("top")).solve(
            model.traction_load("xplus", 5.0, np.array([-1.0, 0.0, -1.0])), "bonded")
        fields.append(sensor.recover(res.solution).nodal_MPa)
    assert np.abs(fields[0] - fields[1]).max() < 1e-9 * np.abs(fields[1]).max()
