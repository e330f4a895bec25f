"""Rig ``cubic-hexapod`` (seed 004): geometry, the two derivations, designs, notebook."""

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from avis_design import hexapod, rigs
from avis_design.mechanics.model import assert_symbolically_equal

L0 = 0.4064


RIG = "cubic-hexapod"  # conftest gives the rig, kane and newton fixtures


# -- geometry -----------------------------------------------------------------------------------
def test_adjacent_legs_orthogonal_and_equal_length():
    g = hexapod.cubic(L0)
    e = g.directions
    np.testing.assert_allclose(g.lengths, L0, rtol=1e-14)
    for i in range(6):
        assert abs(e[i] @ e[(i + 1) % 6]) < 1e-14  # neighbours orthogonal
        assert abs(abs(e[i] @ e[(i + 3) % 6]) - 1) < 1e-14  # opposite legs parallel (same cube axis)
    # plates parallel, L/sqrt(3) apart; joints on circles of radius L sqrt(2/3)
    np.testing.assert_allclose(g.top[:, 2], L0 / (2 * np.sqrt(3)), atol=1e-15)
    np.testing.assert_allclose(g.base[:, 2], -L0 / (2 * np.sqrt(3)), atol=1e-15)
    np.testing.assert_allclose(np.hypot(g.top[:, 0], g.top[:, 1]), L0 * np.sqrt(2 / 3), rtol=1e-14)


def test_jacobian_cube_centre_decouples():
    g = hexapod.cubic(L0)
    Ji = g.jacobian_inverse()
    np.testing.assert_allclose(Ji.T @ Ji, np.diag([2, 2, 2, L0**2 / 2, L0**2 / 2, 2 * L0**2]), atol=1e-14)
    np.testing.assert_allclose(g.jacobian() @ Ji, np.eye(6), atol=1e-12)


def test_jacobian_at_plate_centroid_has_the_seeds_entries():
    """Seed 004 prints J^-1 at the mobile-plate centre in cube axes: entries 0, +-1, +-L/3, +-2L/3."""
    L = 3.0
    g = hexapod.cubic(L, frame="cube")
    centroid = g.top.mean(axis=0)
    Ji = g.jacobian_inverse(centroid)
    allowed = np.array([0.0, 1.0, 1.0, 2.0])  # |entry| / (L/3) for the moment columns, 1 for the force columns
    assert set(np.round(np.abs(Ji[:, :3]).ravel(), 12)) == {0.0, 1.0}
    assert set(np.round(np.abs(Ji[:, 3:]).ravel() / (L / 3), 12)) <= set(allowed)
    assert np.any(np.isclose(np.abs(Ji[:, 3:]), 2 * L / 3))


def test_virtual_work_eq_2_2():
    """f = J^T F gives leg forces that produce the wrench F (F = J^-T f)."""
    g = hexapod.cubic(L0, 0.05)
    F = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])
    f = g.jacobian().T @ F
    e, arm = g.directions, g.top
    wrench = np.concatenate([e.T @ f, np.cross(arm, e).T @ f])
    np.testing.assert_allclose(wrench, F, atol=1e-12)


def test_uniformity_cubic_is_one_noncubic_lower():
    assert hexapod.uniformity(hexapod.cubic(L0)) == pytest.approx(1.0, abs=1e-14)
    # a typical flight-simulator hexapod: legs pairwise close at the top, steeper than the cube edges
    flat = hexapod.general(0.5, 0.3, 0.35, [-10, 10, 110, 130, 230, 250], [-50, 50, 70, 170, 190, 290])
    u = hexapod.uniformity(flat)
    assert 0 < u < 0.9
    # authority: the cubic is isotropic, the other is not
    dirs = np.random.default_rng(0).standard_normal((50, 3))
    a_cubic = [hexapod.authority(hexapod.cubic(L0), d) for d in dirs]
    a_flat = [hexapod.authority(flat, d) for d in dirs]
    np.testing.assert_allclose(a_cubic, np.sqrt(2), rtol=1e-12)
    assert min(a_flat) / max(a_flat) >= u - 1e-12 and max(a_flat) / min(a_flat) > 1.1


def test_appendix_two_actuator_uniformity_peaks_at_orthogonal():
    th = np.linspace(-np.pi / 2, np.pi / 2, 2001)
    r = hexapod.uniformity_two_actuators(th)
    assert abs(abs(th[np.argmax(r)]) - np.pi / 2) < 1e-12
    assert r.max() == pytest.approx(1 / np.sqrt(2))
    # the seed's minimum f = f1 sin(theta) at p = -cos(theta), checked by brute force
    p = np.linspace(-1, 1, 20001)
    for t in (0.3, 1.0, 1.4):
        mag = np.hypot(1 + p * np.cos(t), p * np.sin(t))
        assert mag.min() == pytest.approx(np.sin(t), rel=1e-6)
        assert mag.max() == pytest.approx(np.sqrt(2 + 2 * np.cos(t)), rel=1e-12)


# -- the model ------------------------------------------------------------------------------------
def test_rig_sources():
    path = rigs.builtin_path("cubic-hexapod")
    rig = rigs.load("cubic-hexapod")
    for name, p in rig.parameters.items():
        assert p.source.startswith("seed 004") or p.source.startswith("assumed: "), (name, p.source)
    assert rig.parameters["L"].source.startswith("seed 004")
    assert rig.values["L"] == pytest.approx(0.4064)
    assert path.exists()


def test_kane_and_newton_agree_symbolically(kane, newton):
    assert_symbolically_equal(kane, newton)
    for a, b in zip(kane.sensors, newton.sensors):
        assert (a.Cv - b.Cv).applyfunc(sp.expand) == sp.zeros(1, 6)


def test_model_is_jacobian_quadratic_form(kane):
    """K = J^-T diag(k) J^-1, D likewise, B = J^-T, K0 = K (base under the legs), at h != 0 and unequal legs."""
    from derivations import cubic_hexapod as ch

    ov = {"h": 0.07, **{f"k_{i}": 1e6 * (1 + 0.1 * i) for i in range(1, 7)},
          **{f"c_{i}": 100.0 * i for i in range(1, 7)}}
    num = kane.numeric(**ov)
    g = ch.geometry(kane, **ov)
    Ji = g.jacobian_inverse()
    kk = [ov[f"k_{i}"] for i in range(1, 7)]
    cc = [ov[f"c_{i}"] for i in range(1, 7)]
    np.testing.assert_allclose(num.K, g.stiffness(kk), rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(num.D, Ji.T @ np.diag(cc) @ Ji, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(num.B, Ji.T, atol=1e-14)
    np.testing.assert_allclose(num.K0, num.K, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(num.sensors_v, Ji, atol=1e-14)


def test_translations_decouple_at_cube_centre(kane):
    K = kane.numeric().K
    k = kane.values["k_1"]
    np.testing.assert_allclose(K[:3, :3], 2 * k * np.eye(3), rtol=1e-12)
    assert np.max(np.abs(K[:3, 3:])) < 1e-9 * k
    assert np.max(np.abs(K - np.diag(np.diag(K)))) < 1e-9 * k  # fully diagonal
    K_off = kane.numeric(h=0.05).K  # CoM above the cube centre: translation-rotation coupling
    assert np.max(np.abs(K_off[:3, 3:])) > 1e-3 * k
    np.testing.assert_allclose(K_off[:3, :3], 2 * k * np.eye(3), rtol=1e-12)  # the translational block stays diagonal


def test_natural_frequencies(kane):
    v = kane.values
    f = kane.modes().frequencies_hz
    k, m, L = v["k_1"], v["m"], v["L"]
    expect = sorted([np.sqrt(2 * k / m)] * 3 + [np.sqrt(k * L**2 / 2 / v["Ixx"])] * 2 + [np.sqrt(2 * k * L**2 / v["Izz"])])
    np.testing.assert_allclose(f, np.array(expect) / (2 * np.pi), rtol=1e-10)
    assert 20 < f[0] < f[-1] < 150  # the seed's observed resonances span 13.7-79.1 Hz
    assert f[2] == pytest.approx(62.4, abs=0.1)  # translational modes placed at the seed's 62.4 Hz
    assert np.all((kane.modes().damping_ratios > 0.01) & (kane.modes().damping_ratios < 0.1))


def test_acceleration_plant_is_leg_projection(kane):
    from derivations import cubic_hexapod as ch

    sys = ch.acceleration_plant(kane, (0, 0, 1.0, 0, 0, 0))
    assert sys.input_labels[-1] == "w" and sys.output_labels[0] == "a_top_1"
    # high-frequency feedthrough of the forces: J^-1 M^-1 J^-T
    num = kane.numeric()
    Ji = ch.leg_matrix(kane)
    np.testing.assert_allclose(np.asarray(sys.D)[:, :6], Ji @ np.linalg.solve(num.M, Ji.T), rtol=1e-10)
    # far below the modes the plate follows the base rigidly: a_top_i = e_i . (base acceleration)
    low = np.asarray(sys(2j * np.pi * 0.01))[:, 6]
    np.testing.assert_allclose(low, hexapod.cubic(kane.values["L"]).directions[:, 2], rtol=1e-6)
    # the reduced plant (uncontrollable base states dropped) equals J^-1 times the full model's FRF
    direction = np.array([0.3, -0.2, 1.0, 0.5, 0.3, 0.0])
    red = ch.acceleration_plant(kane, direction)
    full = kane.to_statespace(outputs=[f"{c}_ddot" for c in kane.coordinates], floor="acceleration")
    assert red.nstates == 14 and full.nstates == 24
    for f in (5.0, 62.4, 300.0):
        Hf = np.asarray(full(2j * np.pi * f))
        Hr = np.asarray(red(2j * np.pi * f))
        np.testing.assert_allclose(Hr[:, :6], Ji @ Hf[:, :6], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Hr[:, 6], Ji @ Hf[:, 6:] @ direction, rtol=1e-9, atol=1e-12)


# -- designs --------------------------------------------------------------------------------------
def test_skyhook_design_damping_matches_prediction(rig):
    from avis_design import designs

    res = designs.design(rig, "skyhook", zeta=0.4)
    assert res.closed_loop.stable and res.controller.kind == "skyhook"
    assert res.controller.input_names == [f"v_top_{i}" for i in range(1, 7)]
    pred = np.sort(res.figures["predicted_zeta"])
    cl = res.closed_loop
    zeta = np.sort(cl.damping[cl.poles.imag > 0])
    np.testing.assert_allclose(zeta, pred, rtol=1e-8)
    assert pred[0] == pytest.approx(0.4)


def test_modal_skyhook_design(rig):
    from avis_design import designs

    res = designs.design(rig, "modal-skyhook", zeta=0.7)
    assert res.closed_loop.stable
    assert res.figures["closed_loop_min_damping"] > 0.7  # passive leg damping adds to the design's 0.7
    assert "modal-skyhook" in designs.available("cubic-hexapod") and "skyhook" in designs.available("cubic-hexapod")


def test_skyhook_exports(rig, tmp_path):
    from avis_design import designs, export

    res = designs.design(rig, "skyhook")
    paths = export.write(res.controller, tmp_path, fs_hz=2000.0, basename="cubic_skyhook")
    assert paths and all(Path(p).exists() for p in (paths.values() if isinstance(paths, dict) else paths))
