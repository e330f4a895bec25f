"""linearize_kane / linearize_energies on a 1-DOF mass-spring-damper: signs and equilibrium check."""

import pytest
import sympy as sp
import sympy.physics.mechanics as me

from avis_design.mechanics.linearize import EquilibriumError, linearize_energies, linearize_kane

m, k, c, g = sp.symbols("m k c g", positive=True)


def kane_1dof(preload: bool):
    q, u = me.dynamicsymbols("q u")
    x0, v0 = me.dynamicsymbols("x0 v0")
    F = me.dynamicsymbols("F")
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", q * N.z)
    P.set_vel(N, u * N.z)
    spring = -(k * (q - x0) + c * (u - v0)) * N.z
    weight = -m * g * N.z + (m * g * N.z if preload else 0 * N.z)
    km = me.KanesMethod(N, q_ind=[q], u_ind=[u], kd_eqs=[q.diff() - u])
    fr, frs = km.kanes_equations([me.Particle("p", P, m)], [(P, spring + weight + F * N.z)])
    return fr + frs, [q], [u], [F], [x0], [v0]


def test_kane_signs_match_eq_1():
    lin = linearize_kane(*kane_1dof(preload=True))
    assert (lin.M[0], lin.D[0], lin.K[0], lin.B[0], lin.K0[0], lin.D0[0]) == (m, c, k, 1, k, c)


def test_non_equilibrium_is_refused():
    with pytest.raises(EquilibriumError, match="not an equilibrium"):
        linearize_kane(*kane_1dof(preload=False))


def test_energy_route_agrees_and_checks_equilibrium():
    q, u, x0, v0, F = sp.symbols("q u x0 v0 F", real=True)
    T, R, P = m * u**2 / 2, c * (u - v0) ** 2 / 2, F * u
    lin = linearize_energies(T, k * (q - x0) ** 2 / 2, R, P, [q], [u], [F], [x0], [v0])
    assert (lin.M[0], lin.D[0], lin.K[0], lin.B[0], lin.K0[0], lin.D0[0]) == (m, c, k, 1, k, c)
    with pytest.raises(EquilibriumError):
        linearize_energies(T, k * (q - x0) ** 2 / 2 + m * g * q, R, P, [q], [u], [F], [x0], [v0])


def pendulum(with_torque=True):
    """Point mass m on a massless rod l, angle th from hanging down, torque T at the pivot."""
    l = sp.Symbol("l", positive=True)
    th, w = me.dynamicsymbols("th w")
    T = me.dynamicsymbols("T")
    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", [th, N.z])
    A.set_ang_vel(N, w * N.z)
    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", -l * A.y)
    P.v2pt_theory(O, N, A)
    km = me.KanesMethod(N, q_ind=[th], u_ind=[w], kd_eqs=[th.diff() - w])
    loads = [(P, -m * g * N.y)] + ([(A, T * N.z)] if with_torque else [])
    fr, frs = km.kanes_equations([me.Particle("p", P, m)], loads)
    return km, fr + frs, th, w, T, l


@pytest.mark.parametrize("angle,sign", [(0, 1), (sp.pi, -1)])
def test_pendulum_against_sympy_linearize(angle, sign):
    """Hanging (K = +m g l) and inverted (K = -m g l, op_point th = pi): same as sympy's own
    KanesMethod.linearize (an independent route: Linearizer on the full equations)."""
    km, eqs, th, w, T, l = pendulum()
    lin = linearize_kane(eqs, [th], [w], [T], op_point={th: angle})
    assert (lin.M[0], lin.D[0], lin.K[0], lin.B[0]) == (m * l**2, 0, sign * m * g * l, 1)
    assert all(s.is_positive for s in lin.K.free_symbols)  # the original symbols, assumptions kept
    Ms, A, Bs, _ = km.linearize(op_point={th: angle, w: 0, w.diff(): 0, T: 0}, A_and_B=False)
    # sympy's linearizer negates the mass block: M = -Ms[u, u'], K = +A[u, q], B = -Bs[u]
    assert sp.simplify(-Ms[1, 1] - lin.M[0]) == 0 and sp.simplify(A[1, 0] - lin.K[0]) == 0
    assert sp.simplify(-Bs[1, 0] - lin.B[0]) == 0


def test_leftover_time_functions_are_named():
    km, eqs, th, w, T, l = pendulum()
    with pytest.raises(ValueError, match=r"time-dependent terms.*T\(t\)"):
        linearize_kane(eqs, [th], [w], [])  # the torque was not declared as an input
    with pytest.raises(EquilibriumError, match="not an equilibrium"):
        linearize_kane(eqs, [th], [w], [T], op_point={th: sp.pi / 2})  # horizontal rod
