"""Rig ``iss-rack`` (seed 002): derivation by two routes, structure, check, designs, notebook."""

from __future__ import annotations


import control
import numpy as np
import pytest
import sympy as sp

from avis_design import rigs
from avis_design.analysis import controllability, observability
from avis_design.rigs import RigError
from avis_design.synthesis.hinfinity import SynthesisError
from derivations import iss_rack



RIG = "iss-rack"  # conftest gives the rig, kane and newton fixtures


@pytest.fixture(scope="module")
def hinf(rig, kane):
    from derivations.designs import iss_rack as d

    return d.iss_hinf_sf(rig, model=kane)


@pytest.fixture(scope="module")
def pid(rig, kane):
    from derivations.designs import iss_rack as d

    return d.iss_pid(rig, model=kane)


def _random_values(rng):
    """A random, physically valid parameter set (asymmetric inertias, any h)."""
    vals = {}
    for name, spec in iss_rack.PARAMETERS.items():
        vals[name] = float(rng.uniform(0.2, 2.0)) if spec.rule != "any" else float(rng.uniform(-1.0, 1.0))
    vals["m_F"] *= 300.0
    return vals


# ----------------------------------------------------------------------- structure (seed facts)
def test_structure_48_coordinates_42_constraints_6_independent():
    assert iss_rack.grubler() == 6  # eq. (1)
    kd = iss_rack.kane_derivation_cached()
    assert len(kd.q) == 48 and len(kd.u) == 48  # eq. (44)
    assert kd.constraints.shape == (42, 1)  # eqs. (55)-(56): 7 legs x (3 velocity + 3 angular velocity)
    assert kd.M48.shape == (48, 48)
    rng = np.random.default_rng(1)
    vals = _random_values(rng)
    subs = {iss_rack.SYM[k]: v for k, v in vals.items()}
    C = np.array(kd.C42.xreplace(subs).evalf(), dtype=float)
    assert np.linalg.matrix_rank(C) == 42  # 48 - 42 = 6 independent speeds
    T = np.array(sp.Matrix.vstack(sp.eye(6), kd.A).xreplace(subs).evalf(), dtype=float)
    assert np.max(np.abs(C @ T)) < 1e-12  # eq. (47): u_dep = A u^1 satisfies the constraints
    # 17 bodies: the 48 x 48 mass matrix couples leg blocks only through the platform (leg 1)
    M48 = np.array(kd.M48.xreplace(subs).evalf(), dtype=float)
    for i in range(1, 8):
        for j in range(8):
            if i != j:
                assert np.all(M48[6 * i:6 * i + 6, 6 * j:6 * j + 6] == 0)


def test_seed_coordinates_are_a_congruence_of_the_platform_ones(kane):
    """In the seed's independent coordinates q^1 (leg 1's joints, eq. 52) the reduced Kane
    matrices T^T M48 T are J1^T M J1 of the platform-pose model (x = J1 q^1, eq. 61)."""
    kd = iss_rack.kane_derivation_cached()
    subs = {iss_rack.SYM[k]: v for k, v in kane.values.items()}
    ev = lambda m: np.array(m.xreplace(subs).evalf(), dtype=float)  # noqa: E731
    T, J1 = ev(sp.Matrix.vstack(sp.eye(6), kd.A)), ev(kd.J1)
    num = kane.numeric()
    for big, small in ((kd.M48, num.M), (kd.K48, num.K), (kd.D48, num.D)):
        B48 = ev(big)
        assert np.allclose(B48, B48.T, atol=1e-12 * np.max(np.abs(B48)))
        assert np.allclose(T.T @ B48 @ T, J1.T @ small @ J1, rtol=1e-10, atol=1e-10 * np.max(np.abs(small)))
    assert np.allclose(T.T @ ev(kd.B48), J1.T @ num.B, atol=1e-12)


def test_matrices_symmetric_and_definite(kane):
    for key in ("M", "D", "K"):
        X = getattr(kane, key)
        assert (X - X.T).applyfunc(sp.cancel).is_zero_matrix, key
    num = kane.numeric()
    assert np.all(np.linalg.eigvalsh(num.M) > 0)
    assert np.all(np.linalg.eigvalsh(num.K) > 0)  # hinge springs hold every platform direction
    assert np.all(np.linalg.eigvalsh(num.D) > 0)  # 8 dampers along 8 legs span all 6 directions
    assert kane.B.shape == (6, 14) and kane.K0.shape == (6, 0)
    assert list(kane.inputs) == [f"F_{i}" for i in range(1, 9)] + list(iss_rack.DISTURBANCES)


def test_kane_equals_linearise_first_symbolically(kane, newton):
    for key in ("M", "D", "K", "B"):
        diff = (getattr(kane, key) - getattr(newton, key)).applyfunc(sp.cancel)
        assert diff.is_zero_matrix, key
    for sk, sn in zip(kane.sensors, newton.sensors):
        assert sk.name == sn.name
        assert (sk.Cq - sn.Cq).applyfunc(sp.cancel).is_zero_matrix, sk.name


def test_routes_agree_numerically_at_random_parameters(kane, newton):
    rng = np.random.default_rng(20260212)
    for _ in range(4):
        vals = _random_values(rng)
        a, b = kane.numeric(**vals), newton.numeric(**vals)
        for key in ("M", "D", "K", "B", "sensors_q"):
            x, y = getattr(a, key), getattr(b, key)
            assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y)), key


def test_routes_disagree_when_the_physics_differs(kane, newton):
    """The comparison can fail: a model with the slider CoM misplaced differs from the Kane one."""
    moved = newton.M.xreplace({iss_rack.a_2: iss_rack.a_2 + iss_rack.l_1})
    subs = {iss_rack.SYM[k]: v for k, v in kane.values.items()}
    diff = np.array((kane.M - moved).xreplace(subs).evalf(), dtype=float)
    assert np.max(np.abs(diff)) > 1e-3 * np.max(np.abs(kane.numeric().M))


def test_disturbance_wrench_and_reciprocity(kane):
    B = kane.B
    assert (B[:, 8:] - sp.eye(6)).is_zero_matrix  # force at F*, torque on the platform (eq. 35)
    for i, s in enumerate(kane.sensors):
        # virtual power: the VCM force column is the gradient of its stroke (q4^i)
        assert (B[:, i] - s.Cq.T).applyfunc(sp.cancel).is_zero_matrix
    # a vertical lift strokes the four vertical legs one to one (legs 1-4 along +y)
    for i in range(4):
        assert sp.simplify(kane.sensors[i].Cq[1]) == 1
    assert kane.sensors[4].Cq[0] == 1 and kane.sensors[6].Cq[2] == 1


def test_stiffness_of_one_hinge_by_hand():
    """Only k_5 != 0: K = k_5 sum_i g_i g_i^T with g_i the lever angle q5 per unit pose (by hand)."""
    G = iss_rack.leg_inverse_jacobian(0)
    # leg 1 vertical at (r_x, -b, r_z): q5 = v_z(F_1)/L, v_z(F_1) = z + phi*(-b) - theta*r_x
    L = iss_rack.L
    expect = sp.Matrix([[0, 0, 1 / L, -iss_rack.b / L, -iss_rack.r_x / L, 0]])
    assert (G[4, :] - expect).applyfunc(sp.cancel).is_zero_matrix


def test_modes_rack_scale(kane):
    f = kane.modes().frequencies_hz
    assert f.shape == (6,) and np.all(f > 0.01) and np.all(f < 1.0)  # microgravity isolation: sub-Hz


# ----------------------------------------------------------------------- rig file
def test_rig_file_documents_every_value(rig):
    assert set(rig.parameters) == set(iss_rack.PARAMETERS)
    for p in rig.parameters.values():
        assert p.source.startswith("assumed:") or p.source.startswith("seed"), p.name


def test_rig_file_bad_input(tmp_path):
    text = rigs.builtin_path("iss-rack").read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('m_F = { value = 400.0', 'm_F = { value = -400.0'), encoding="utf-8")
    with pytest.raises(RigError, match="m_F"):
        rigs.load(bad)
    bad.write_text(text.replace("k_1 =", "k_7 ="), encoding="utf-8")
    with pytest.raises(RigError, match="k_7"):
        rigs.load(bad)


def test_unknown_method_and_output(rig, kane):
    with pytest.raises(ValueError, match="unknown derivation method"):
        rig.derive("lagrange")
    with pytest.raises(ValueError, match="unknown output"):
        kane.to_statespace(outputs=["q4_1"], floor=None)


# ----------------------------------------------------------------------- check (eqs. 65-66)
def test_controllable_and_observable_rank_12(kane):
    sys_ = kane.to_statespace(outputs=list(iss_rack.MEASUREMENTS), floor=None,
                              inputs=[f"F_{i}" for i in range(1, 9)])
    ctrb, obsv = controllability(sys_), observability(sys_)
    assert ctrb.controllable and obsv.observable
    assert ctrb.rank == 12 and obsv.rank == 12
    assert ctrb.pbh_margins.min() > 1e-2 and obsv.pbh_margins.min() > 1e-2


def test_accelerations_alone_are_enough_and_a_hidden_copy_is_found(kane):
    acc = kane.to_statespace(outputs=[f"{c}_ddot" for c in kane.coordinates], floor=None)
    assert observability(acc).observable
    # a structurally hidden mode is found: a decoupled copy of the plant next to it
    sys_ = kane.to_statespace(outputs=list(iss_rack.MEASUREMENTS), floor=None, inputs=list(iss_rack.ACTUATORS))
    doubled = control.ss(np.block([[sys_.A, np.zeros((12, 12))], [np.zeros((12, 12)), sys_.A]]),
                         np.vstack([sys_.B, np.zeros((12, 8))]), np.hstack([sys_.C, sys_.C]), sys_.D)
    rep = controllability(doubled)
    assert not rep.controllable and rep.rank == 12


def test_cli_check(rig, kane):
    from click.testing import CliRunner

    from avis_design.cli import main

    res = CliRunner().invoke(main, ["check", "iss-rack"])
    assert res.exit_code == 0, res.output
    assert "rank 12/12" in res.output and "NOT" not in res.output


# ----------------------------------------------------------------------- designs
def test_hinf_state_feedback_verified(hinf, kane):
    fig = hinf.figures
    assert hinf.closed_loop.stable and hinf.controller.sys.nstates == 0
    assert fig["gamma_opt"] <= fig["gamma_design"] and fig["gamma_closed_loop"] <= fig["gamma_design"] * 1.001
    assert fig["riccati_residual_rel"] < 1e-8 and fig["K_equals_B2T_P"] < 1e-12  # eqs. (74), (75)
    # independent frequency sweep of w -> z: never above the certified norm
    from derivations.designs import iss_rack as d

    P = d.state_plant(kane)
    K = -hinf.controller.sys.D
    C1, D12 = d.hinf_weights(12, 8, 100.0, 1e8, 1.0)
    cl = control.ss(P.A - P.B[:, :8] @ K, P.B[:, 8:], C1 - D12 @ K, 0)
    w = np.logspace(-4, 3, 400)
    H = cl.frequency_response(w).complex
    peak = max(np.linalg.norm(H[:, :, k], 2) for k in range(len(w)))
    assert peak <= fig["gamma_closed_loop"] * (1 + 1e-6)
    assert peak >= 0.9 * fig["gamma_closed_loop"]
    for c in kane.coordinates:  # the seed's claim: the step disturbance is attenuated on every axis
        assert fig[f"step_peak_{c}_closed"] < fig[f"step_peak_{c}_open"]


def test_hinf_bad_input(rig, kane, hinf):
    from derivations.designs import iss_rack as d

    with pytest.raises(ValueError, match="weights"):
        d.iss_hinf_sf(rig, n=0.0, model=kane)
    with pytest.raises(SynthesisError):
        d.iss_hinf_sf(rig, gamma=0.5 * hinf.figures["gamma_opt"], model=kane)


def test_pid_decoupling_and_margins(pid, kane):
    from derivations.designs import iss_rack as d

    num = kane.numeric()
    Bstar, Kstar, lam = d.decoupler(kane)
    assert np.allclose(num.B[:, :8] @ Bstar, np.eye(6), atol=1e-12)  # B B* = I (eq. 67, corrected)
    residual = np.linalg.solve(num.M, num.K - Kstar)
    assert np.allclose(residual, np.diag(lam), atol=1e-12 * np.max(lam))  # diagonal residual stiffness
    fig = pid.figures
    assert pid.closed_loop.stable
    assert fig["phase_margin_min_deg"] > 45
    for c in kane.coordinates:
        assert fig[f"step_peak_{c}_closed"] < 0.1 * fig[f"step_peak_{c}_open"]
    # the gain margins are real: check them on the eigenvalues of each broken loop
    (Ac, Bc, _, _), (Ca, Da), _, _ = d.pid_controller_matrices(kane)
    for m in d.loop_at_a_time_margins(kane, Ac, Bc, Ca, Da):
        L = m["loop"]
        unstable = lambda a: np.max(np.linalg.eigvals(L.A - a * L.B @ L.C).real) > 0  # noqa: E731
        assert not unstable(1.0) and not unstable(10.0)
        if m["gain_margin_lower"] > 0:
            assert unstable(0.9 * m["gain_margin_lower"]) and not unstable(1.1 * m["gain_margin_lower"])


def test_pid_bad_input(rig, kane):
    from derivations.designs import iss_rack as d

    with pytest.raises(ValueError, match="ratio"):
        d.iss_pid(rig, ratio=0.5, model=kane)


def test_designs_registered_and_exported(hinf, pid, kane, tmp_path):
    from avis_design import designs, export

    from avis_design.designs.base import REGISTRY

    assert sorted(REGISTRY["iss-rack"]) == ["hinf-sf", "pid"]  # the rig's own; generic kinds come after them
    assert designs.available("iss-rack")[:2] == ["hinf-sf", "pid"]
    plant_outputs = set(kane.output_names())
    for res in (hinf, pid):
        assert set(res.controller.input_names) <= plant_outputs
        assert res.controller.output_names == [f"F_{i}" for i in range(1, 9)]
        paths = export.write(res.controller, tmp_path, fs_hz=1000.0, formats=("json",))
        assert paths["json"].stat().st_size > 1000


# ----------------------------------------------------------------------- notebook

