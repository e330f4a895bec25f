"""Rig ``two-path`` (seed 003): source mass on two active structural paths over a receiver.

Liette, Dreyer & Singh, "Interaction between two active structural paths for source mass
motion control over mid-frequency range", JSV 333 (2014) 2369-2385, Sec. 3, eqs. (1)-(5).

A rigid source bar (m_1, I_y1) sits on two vertical paths.  Path i is a piezoelectric
stack (stiffness k_m1 / k_m2, attached to the source) carrying a stack mass (m_3 / m_4),
in series with a rubber mount (k_m3 / k_m4) attached to a rigid receiver bar (m_2, I_y2),
which rests on two compliant base mounts (k_b1, k_b2) on a massive (fixed) frame.
Six degrees of freedom, derived two independent ways:

* :func:`derive_kane` -- ``sympy.physics.mechanics.KanesMethod`` with rigid bodies, stack
  particles, exact (sin/cos) attachment points and vertical spring loads, linearised by
  :func:`avis_design.mechanics.linearize.linearize_kane`;
* :func:`derive_newton` -- Newton's second law written by hand per body (the seed's route):
  linear mount deflections, mount forces, force and moment balance of each body; the
  matrices are the Jacobians of those linear equations.

Both give the same M, K, B (``tests/test_two_path.py`` asserts it symbolically).

Conventions
-----------
* q = [eps_g1, eps_g2, eps_g3, eps_g4, theta_g1, theta_g2] (seed order, eq. 1): vertical
  CoM motions of source, receiver, stack 3, stack 4 (m) and pitch of source and receiver
  (rad).  Motion is in the x-z plane, z up; theta is the rotation about +y of a
  right-handed (x, y, z) frame, so a body point at x = a moves vertically by -a*theta.
* The seed's printed K (eq. 3) fixes the geometry: path 1 is at x = +l_s1 and path 2 at
  x = -l_s2 (x points from path 2 towards path 1), the base mounts at x = +l_r1 (k_b1) and
  x = -l_r2 (k_b2), and the mount attachment motions are
  xi_m1_g1 = eps_g1 - l_s1 theta_g1, xi_m2_g1 = eps_g1 + l_s2 theta_g1 (source) and
  xi_m1_g2 = eps_g2 - l_s1 theta_g2, xi_m2_g2 = eps_g2 + l_s2 theta_g2 (receiver: the
  rubber mounts are vertical, so they reach the receiver at the same x as the source).
* The disturbance w_1 enters as W = {w_1, 0, 0, 0, w_1 d, 0} (eq. 1): it acts at a source
  point whose vertical motion is eps_g1 + d theta_g1, i.e. at x = -d, on the path-2 side of
  the source CoM (same side as xi_m2_g1).  d may be negative (other side).
* Control forces (eq. 1, F = {0, 0, f_3, f_4, 0, 0}): the stack force is applied at the
  stack mass only (seed Sec. 2: "the stack force ... is analytically applied at the
  corresponding discrete mass and is transmitted to both the source and receiver masses"
  through the mounts).  Inputs are ("w_1", "f_3", "f_4"), all in N, positive up.
* Structural damping (eqs. 1-3): every mount has a complex stiffness k (1 + i eta).  The
  :class:`~avis_design.mechanics.MechanicalModel` holds only real matrices, so the model
  carries the real stiffness K, and D = 0 (there is no viscous damping in the seed's
  frequency-domain model); the hysteretic part is the separate loss matrix
  H = sum_e eta_e k_e dK/dk_e (:func:`loss_matrix`), K_complex = K + i H
  (:func:`complex_stiffness`).  The loss factors eta_* are parameters of the model (they
  appear in no real matrix).  For time-domain work eq. (6) gives the equivalent viscous
  damping at one frequency, D = H / omega (:func:`viscous_damping`).
* Gravity is left out: the mounts are vertical and the bodies do not move sideways, so
  the preloads that carry the weights give no geometric stiffness (the moment of a
  vertical preload F0 at x = a is -a F0 cos(theta), whose theta-derivative vanishes at 0).
* No floor inputs: the seed's frame is massive and fixed (K0, D0 have no columns).
* Mount coordinates (eqs. 4-5): q = Pi q' with
  q' = [xi_m1_g1, xi_m2_g1, eps_g3, eps_g4, xi_m1_g2, xi_m2_g2] (:data:`PI`).  As in the
  seed, M' = M Pi and K' = K Pi (eq. 5 is the inertial equation with q substituted, not a
  congruence), so H' = [kappa Pi]^-1 maps the inertial force vector F + W to q'.

Reading of the print (OCR)
--------------------------
Each entry is in :data:`PRINT_READINGS` (or :data:`TABLE2_CORRECTIONS`) and tested:

* eq. (3) -- the OCR renders minus signs as U+FFFD and flattens the upper triangle row
  by row ("symmetric" below); row 3's "k_m1 l_s1  k_m3 l_s1" carry no sign and are read +.
  Read that way every entry agrees with both derivations (:func:`printed_stiffness`):
  no correction needed.
* eq. (1) -- W = {w1 0 0 0 w1 d 0}: w1 acts on the path-2 side of the source CoM.
* eq. (4) -- Pi is lost in the extraction; rebuilt as the inverse of the attachment map,
  confirmed by (A.1).
* eq. (5) -- M' = M Pi, K' = K Pi (not a congruence): H' = [kappa Pi]^-1 acts on F + W.
* eq. (A.1) -- rows 2 and 6 print m_1, I_1 for the receiver's m_2, I_y2 (equal under the
  symmetry); the derived (-omega^2 M + K~) Pi equals it entry by entry.
* eq. (A.3) -- the 5x5 is the minor M_32 of kappa'; -M_32 = det(kappa') H'_23.
* eqs. (A.12), (A.16) -- a big parenthesis lost its opening: alpha_B2 = 2(I1/(ls^2 m1) +
  lr^2/ls^2 - 1 - lr^2 m1/I1), alpha_C3 = 2(I1/(ls^2 m1) + ls^2 m1/I1 - 2).  With that
  reading Im{A}, Im{B}, Im{C} of (A.6)-(A.8) equal the model's exactly.
* eq. (A.9) -- print error: the 4 k_m1 k_m3^2 alpha_D2 term of Im{D} lacks a factor
  l_s^2/l_r^2 (derived from the model; the other four terms are right).  (A.10) is right
  as printed.
* eqs. (A.23)-(A.25) -- the same missing l_s^2/l_r^2 in the k_m1 k_m3^2 alpha_D2 and
  k_m1 k_m3 alpha_D2 terms, and a missing factor 2 in the lambda_t term of A_eta
  (2 l_s^2/(I_1 - l_s^2 m_1)); "m1m3" reads m_1/m_3.  Corrected, eq. (31) is exact, and
  the seed's iteration (30)-(31) converges to (eta_m3)_t = 0.6802 at 300.71 Hz.
* eq. (6) -- c = eta k / omega.
* eqs. (22)-(23) -- magnitude bars flattened; (23) is the inverse of the 2x2 system (22).
* Table 1 / Sec. 5 -- the symmetric Omega_n = 2 pi {86 119 249 310 1534 1558} rad/s.
* Table 2, k_m1 -- printed 5.46(1 + i0.034) kN/mm, used 5.64: a digit transposition.  Only
  5.64 reproduces the stack-dominated modes of Table 1 (1546 Hz; symmetric 1534 and
  1558 Hz) and the transitional values of Sec. 6 (0.6803 at 300.71 Hz, 1.468 at 200.8 Hz);
  the rig files use 5.64 and say so.

Results (tests/test_two_path.py): undamped modes 84.85 117.02 237.52 302.32 1119.76
1546.31 Hz (Table 1: 85 117 237 302 1120 1546), symmetric 85.86 119.35 248.52 310.15
1534.38 1557.85 Hz (86 119 249 310 1534 1558).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import sympy as sp
import sympy.physics.mechanics as me

from avis_design.mechanics.linearize import LinearMatrices, linearize_kane
from avis_design.mechanics.model import MechanicalModel, Sensor
from avis_design.rigs import ParameterSpec

PARAMETERS: dict[str, ParameterSpec] = {
    "m_1": ParameterSpec("kg", "positive", "source mass"),
    "m_2": ParameterSpec("kg", "positive", "receiver mass"),
    "m_3": ParameterSpec("kg", "positive", "stack mass of path 1"),
    "m_4": ParameterSpec("kg", "positive", "stack mass of path 2"),
    "I_y1": ParameterSpec("kg*m^2", "positive", "source pitch inertia about y through its CoM"),
    "I_y2": ParameterSpec("kg*m^2", "positive", "receiver pitch inertia about y through its CoM"),
    "k_m1": ParameterSpec("N/m", "positive", "stack stiffness of path 1 (source to m_3)"),
    "k_m2": ParameterSpec("N/m", "positive", "stack stiffness of path 2 (source to m_4)"),
    "k_m3": ParameterSpec("N/m", "positive", "rubber mount stiffness of path 1 (m_3 to receiver)"),
    "k_m4": ParameterSpec("N/m", "positive", "rubber mount stiffness of path 2 (m_4 to receiver)"),
    "k_b1": ParameterSpec("N/m", "positive", "base mount stiffness under the receiver at x = +l_r1"),
    "k_b2": ParameterSpec("N/m", "positive", "base mount stiffness under the receiver at x = -l_r2"),
    "eta_m1": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_m1"),
    "eta_m2": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_m2"),
    "eta_m3": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_m3"),
    "eta_m4": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_m4"),
    "eta_b1": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_b1"),
    "eta_b2": ParameterSpec("dimensionless", "nonnegative", "loss factor of k_b2"),
    "l_s1": ParameterSpec("m", "positive", "source CoM to path 1 (x = +l_s1)"),
    "l_s2": ParameterSpec("m", "positive", "source CoM to path 2 (x = -l_s2)"),
    "l_r1": ParameterSpec("m", "positive", "receiver CoM to base mount 1 (x = +l_r1)"),
    "l_r2": ParameterSpec("m", "positive", "receiver CoM to base mount 2 (x = -l_r2)"),
    "d": ParameterSpec("m", "any", "moment arm of w_1: it acts at x = -d (path-2 side for d > 0)"),
}

SYM = {name: sp.Symbol(name, real=True) for name in PARAMETERS}
m_1, m_2, m_3, m_4, I_y1, I_y2 = (SYM[n] for n in ("m_1", "m_2", "m_3", "m_4", "I_y1", "I_y2"))
k_m1, k_m2, k_m3, k_m4, k_b1, k_b2 = (SYM[n] for n in ("k_m1", "k_m2", "k_m3", "k_m4", "k_b1", "k_b2"))
eta_m1, eta_m2, eta_m3, eta_m4, eta_b1, eta_b2 = (
    SYM[n] for n in ("eta_m1", "eta_m2", "eta_m3", "eta_m4", "eta_b1", "eta_b2"))
l_s1, l_s2, l_r1, l_r2, d = (SYM[n] for n in ("l_s1", "l_s2", "l_r1", "l_r2", "d"))

#: (real stiffness, loss factor) of every structural element; k_complex = k (1 + i eta).
ELEMENTS: tuple[tuple[sp.Symbol, sp.Symbol], ...] = (
    (k_m1, eta_m1), (k_m2, eta_m2), (k_m3, eta_m3), (k_m4, eta_m4), (k_b1, eta_b1), (k_b2, eta_b2))

COORDINATES = ("eps_g1", "eps_g2", "eps_g3", "eps_g4", "theta_g1", "theta_g2")
COORDINATE_UNITS = ("m", "m", "m", "m", "rad", "rad")
MOUNT_COORDINATES = ("xi_m1_g1", "xi_m2_g1", "eps_g3", "eps_g4", "xi_m1_g2", "xi_m2_g2")
INPUTS = ("w_1", "f_3", "f_4")
INPUT_UNITS = ("N", "N", "N")
FLOOR: tuple[str, ...] = ()
FLOOR_UNITS: tuple[str, ...] = ()

# Signals the seed's set-up measures (Sec. 4: accelerometers at xi_m1_g1, xi_m2_g1 and
# xi_m2_g2; the fourth channel is w_1).  The sensors are the mount-point displacements;
# the accelerometers read their second derivatives (same observability).
MEASUREMENTS = ("xi_m1_g1", "xi_m2_g1", "xi_m2_g2")

#: Seed 003 Table 1 (model column) and Sec. 5 (symmetric variant), Hz.
TABLE1_MODEL_HZ = (85.0, 117.0, 237.0, 302.0, 1120.0, 1546.0)
TABLE1_EXPERIMENT_HZ = (84.0, 120.0, 255.0, 321.0)
SYMMETRIC_MODEL_HZ = (86.0, 119.0, 249.0, 310.0, 1534.0, 1558.0)

#: The seed's symmetric variant (Sec. 5): path 2 and base mount 2 copy path 1 and mount 1.
SYMMETRY: dict[str, str] = {
    "l_s2": "l_s1", "l_r2": "l_r1", "k_m2": "k_m1", "eta_m2": "eta_m1", "k_m4": "k_m3",
    "eta_m4": "eta_m3", "k_b2": "k_b1", "eta_b2": "eta_b1", "m_2": "m_1", "m_4": "m_3", "I_y2": "I_y1",
}


def symmetric_values(values: dict) -> dict:
    """``values`` with the seed's symmetry (Sec. 5) imposed: path 2 := path 1, etc."""
    out = dict(values)
    for target, source in SYMMETRY.items():
        out[target] = values[source]
    return out


def _mount_positions(q) -> sp.Matrix:
    """Linear mount-attachment motions xi (the q' entries that are not CoM motions)."""
    e1, e2, e3, e4, t1, t2 = q
    return sp.Matrix([e1 - l_s1 * t1, e1 + l_s2 * t1, e3, e4, e2 - l_s1 * t2, e2 + l_s2 * t2])


def _sensors() -> tuple[Sensor, ...]:
    q = sp.symbols(" ".join(COORDINATES), real=True)
    xi = _mount_positions(q)
    out = []
    for name, row in zip(MOUNT_COORDINATES, range(6)):
        if name.startswith("xi"):
            Cq = sp.Matrix([[sp.diff(xi[row], qi) for qi in q]])
            out.append(Sensor(name, "m", Cq, sp.zeros(1, 6), f"vertical motion at mount attachment {name} (seed Fig. 2b)"))
    return tuple(out)


def _model(lin: LinearMatrices, method: str) -> MechanicalModel:
    return MechanicalModel(
        name="two-path", method=method,
        M=lin.M, D=lin.D, K=lin.K, B=lin.B, K0=lin.K0, D0=lin.D0,
        coordinates=COORDINATES, coordinate_units=COORDINATE_UNITS,
        inputs=INPUTS, input_units=INPUT_UNITS, floor_inputs=FLOOR, floor_units=FLOOR_UNITS,
        parameters=tuple(SYM.values()), sensors=_sensors(),
        notes=(
            "structural damping is not in D: K_complex = K + i*H, H = derivations.two_path.loss_matrix(model)",
            "D = 0; eq. (6) viscous equivalent at one frequency: derivations.two_path.viscous_damping",
            *(f"print: {r.where}: {r.reading}" for r in PRINT_READINGS),
            *(f"Table 2 {c.parameter}: printed {c.printed}, used {c.used}: {c.reason}" for c in TABLE2_CORRECTIONS),
        ),
    )


def derive_kane() -> MechanicalModel:
    """Kane's method: two rigid bars, two stack particles, six vertical mounts, three forces."""
    q = me.dynamicsymbols(" ".join(COORDINATES))
    u = me.dynamicsymbols(" ".join(f"u_{c}" for c in COORDINATES))
    e1, e2, e3, e4, t1, t2 = q
    v1, v2, v3, v4, w1_, w2_ = u
    forces = me.dynamicsymbols(" ".join(INPUTS))
    w1, f3, f4 = forces
    t = me.dynamicsymbols._t

    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)

    # Source bar: CoM G1 moves in z, rotates about N.y.  (Static heights drop out of the
    # linear model: every mount acts along N.z on the change of the z-distance.)
    S = N.orientnew("S", "Axis", [t1, N.y])
    S.set_ang_vel(N, w1_ * N.y)
    G1 = O.locatenew("G1", e1 * N.z)
    G1.set_vel(N, v1 * N.z)
    source = me.RigidBody("source", G1, S, m_1, (me.inertia(S, 0, I_y1, 0), G1))
    # Receiver bar.
    R = N.orientnew("R", "Axis", [t2, N.y])
    R.set_ang_vel(N, w2_ * N.y)
    G2 = O.locatenew("G2", e2 * N.z)
    G2.set_vel(N, v2 * N.z)
    receiver = me.RigidBody("receiver", G2, R, m_2, (me.inertia(R, 0, I_y2, 0), G2))
    # Stack masses: particles on the vertical path lines x = +l_s1 (path 1), x = -l_s2 (path 2).
    P3 = O.locatenew("P3", l_s1 * N.x + e3 * N.z)
    P3.set_vel(N, v3 * N.z)
    P4 = O.locatenew("P4", -l_s2 * N.x + e4 * N.z)
    P4.set_vel(N, v4 * N.z)
    stack3, stack4 = me.Particle("stack3", P3, m_3), me.Particle("stack4", P4, m_4)

    def body_point(name, G, frame, x):
        P = G.locatenew(name, x * frame.x)
        P.v2pt_theory(G, N, frame)
        return P

    A1, A2 = body_point("A1", G1, S, l_s1), body_point("A2", G1, S, -l_s2)  # stacks on the source
    C1, C2 = body_point("C1", G2, R, l_s1), body_point("C2", G2, R, -l_s2)  # rubber mounts on the receiver
    E1, E2 = body_point("E1", G2, R, l_r1), body_point("E2", G2, R, -l_r2)  # base mounts on the receiver
    Dw = body_point("Dw", G1, S, -d)  # where w_1 acts (eq. 1: generalised moment +w_1 d)
    ground1, ground2 = O.locatenew("ground1", l_r1 * N.x), O.locatenew("ground2", -l_r2 * N.x)

    zero = {qi: 0 for qi in q}

    def mount(upper, lower, k):
        """Vertical mount: force -k*delta on the upper point, +k*delta on the lower one."""
        gap = (upper.pos_from(O) - lower.pos_from(O)).dot(N.z)
        delta = gap - gap.subs(zero)
        return [(upper, -k * delta * N.z), (lower, k * delta * N.z)]

    loads = [
        *mount(A1, P3, k_m1), *mount(A2, P4, k_m2),
        *mount(P3, C1, k_m3), *mount(P4, C2, k_m4),
        *mount(E1, ground1, k_b1), *mount(E2, ground2, k_b2),
        (Dw, w1 * N.z), (P3, f3 * N.z), (P4, f4 * N.z),
    ]
    loads = [(p, f) for p, f in loads if p not in (ground1, ground2)]
    kane = me.KanesMethod(N, q_ind=q, u_ind=u, kd_eqs=[qi.diff(t) - ui for qi, ui in zip(q, u)])
    fr, frstar = kane.kanes_equations([source, receiver, stack3, stack4], loads)
    lin = linearize_kane(fr + frstar, q, u, forces)
    return _model(lin, "kane")


def _newton_equations(stiffness: dict):
    """Newton's second law per body with mount stiffnesses ``stiffness[k]`` (real or complex).

    Returns (q, qdd, F, residual) with residual = M q'' - (forces) = 0, linear in all.
    """
    q = sp.symbols(" ".join(COORDINATES), real=True)
    qdd = sp.symbols(" ".join(f"{c}_ddot" for c in COORDINATES), real=True)
    F = sp.symbols(" ".join(INPUTS), real=True)
    e1, e2, e3, e4, t1, t2 = q
    a1, a2, a3, a4, al1, al2 = qdd
    w1, f3, f4 = F
    ks = {k: stiffness.get(k, k) for k, _ in ELEMENTS}
    # Mount extensions (tension positive) from the attachment motions of Fig. 2(b).
    xi_m1_g1, xi_m2_g1 = e1 - l_s1 * t1, e1 + l_s2 * t1
    xi_m1_g2, xi_m2_g2 = e2 - l_s1 * t2, e2 + l_s2 * t2
    xi_b1, xi_b2 = e2 - l_r1 * t2, e2 + l_r2 * t2
    f_m1 = ks[k_m1] * (xi_m1_g1 - e3)  # stretched stack 1 pulls the source down and m_3 up
    f_m2 = ks[k_m2] * (xi_m2_g1 - e4)
    f_m3 = ks[k_m3] * (e3 - xi_m1_g2)
    f_m4 = ks[k_m4] * (e4 - xi_m2_g2)
    f_b1 = ks[k_b1] * xi_b1
    f_b2 = ks[k_b2] * xi_b2
    # A vertical force Fz at x = a has moment -a*Fz about +y.
    residual = sp.Matrix([
        m_1 * a1 - (-f_m1 - f_m2 + w1),
        m_2 * a2 - (f_m3 + f_m4 - f_b1 - f_b2),
        m_3 * a3 - (f_m1 - f_m3 + f3),
        m_4 * a4 - (f_m2 - f_m4 + f4),
        I_y1 * al1 - (-l_s1 * (-f_m1) + l_s2 * (-f_m2) + d * w1),
        I_y2 * al2 - (-l_s1 * f_m3 + l_s2 * f_m4 - l_r1 * (-f_b1) + l_r2 * (-f_b2)),
    ])
    return q, qdd, F, residual


def derive_newton() -> MechanicalModel:
    """Newton's second law per body (seed Sec. 3), matrices as Jacobians of the linear equations."""
    q, qdd, F, res = _newton_equations({})
    J = lambda wrt: res.jacobian(sp.Matrix(wrt)).applyfunc(sp.expand)  # noqa: E731
    lin = LinearMatrices(M=J(qdd), D=sp.zeros(6, 6), K=J(q), B=-J(F), K0=sp.zeros(6, 0), D0=sp.zeros(6, 0))
    return _model(lin, "newton")


METHODS = {"kane": derive_kane, "newton": derive_newton}


# --- structural damping ---------------------------------------------------------------
def loss_matrix(model: MechanicalModel) -> sp.Matrix:
    """Hysteretic loss matrix H = sum_e eta_e k_e dK/dk_e of a model's real stiffness K.

    K is linear in the element stiffnesses, so K(k (1 + i eta)) = K + i H exactly.
    """
    H = sp.zeros(model.n, model.n)
    for k, eta in ELEMENTS:
        H += (eta * k) * model.K.diff(k)
    return H.applyfunc(sp.expand)


def newton_complex_stiffness_symbolic() -> tuple[sp.Matrix, sp.Matrix]:
    """(K, H) from Newton's equations written with k_complex = k (1 + i eta) directly.

    An independent route to :func:`loss_matrix` (no differentiation in k).
    """
    q, _, _, res = _newton_equations({k: k * (1 + sp.I * eta) for k, eta in ELEMENTS})
    Kc = res.jacobian(sp.Matrix(q)).applyfunc(sp.expand)
    return Kc.applyfunc(lambda e: sp.re(e)).applyfunc(sp.expand), Kc.applyfunc(lambda e: sp.im(e)).applyfunc(sp.expand)


@functools.lru_cache(maxsize=None)
def _newton_model() -> MechanicalModel:
    return derive_newton()


_LOSS_FUNCTIONS: dict = {}


def _loss_function(model: MechanicalModel):
    key = (sp.ImmutableMatrix(model.K), model.parameters)
    if key not in _LOSS_FUNCTIONS:
        _LOSS_FUNCTIONS[key] = sp.lambdify(model.parameters, loss_matrix(model), modules="numpy", cse=True)
    return _LOSS_FUNCTIONS[key]


def _as_model(model_or_values) -> MechanicalModel:
    if isinstance(model_or_values, MechanicalModel):
        return model_or_values
    return _newton_model().with_values(dict(model_or_values), rig="two-path")


def loss_matrix_numeric(model_or_values, **overrides: float) -> np.ndarray:
    """Numeric H (N/m, N, N m) at the model's values (or a dict of SI values), with overrides."""
    model = _as_model(model_or_values)
    H = _loss_function(model)(*model.parameter_vector(overrides))
    return np.asarray(H, dtype=float).reshape(model.n, model.n)


def complex_stiffness(model_or_values, **overrides: float) -> np.ndarray:
    """K_complex = K + i H (eqs. 1-3) as a complex 6x6 array.

    ``model_or_values``: a two-path :class:`MechanicalModel` holding values (e.g.
    ``rigs.load("two-path").derive()``) or a dict of SI parameter values.
    """
    model = _as_model(model_or_values)
    K = model.numeric(**overrides).K
    return K + 1j * loss_matrix_numeric(model, **overrides)


def viscous_damping(model_or_values, f_hz: float, **overrides: float) -> np.ndarray:
    """Eq. (6): Kelvin-Voigt damping c = eta k / omega at every mount, D = H / omega (N s/m)."""
    omega = 2 * np.pi * float(f_hz)
    if not omega > 0:
        raise ValueError(f"viscous equivalent needs a positive frequency, got {f_hz} Hz")
    return loss_matrix_numeric(model_or_values, **overrides) / omega


# --- mount coordinates (eqs. 4-5) ------------------------------------------------------
def _pi() -> sp.Matrix:
    """Pi of eq. (4): q = Pi q', the inverse of the linear attachment map q' = T q."""
    q = sp.symbols(" ".join(COORDINATES), real=True)
    T = _mount_positions(q).jacobian(sp.Matrix(q))
    return T.inv().applyfunc(sp.simplify)


PI: sp.Matrix = _pi()
_PI_FUNCTION = sp.lambdify((l_s1, l_s2), PI, modules="numpy")


def mount_transformation(model_or_values, **overrides: float) -> np.ndarray:
    """Numeric Pi (eq. 4) at the model's l_s1, l_s2."""
    model = _as_model(model_or_values)
    vals = dict(zip(model.parameter_names, model.parameter_vector(overrides)))
    return np.asarray(_PI_FUNCTION(vals["l_s1"], vals["l_s2"]), dtype=float)


def mount_form(model: MechanicalModel) -> dict[str, sp.Matrix]:
    """The seed's mount-coordinate matrices of eq. (5): M' = M Pi, K' = K Pi, H' = H Pi."""
    return {"M": model.M * PI, "K": (model.K * PI).applyfunc(sp.simplify),
            "H": (loss_matrix(model) * PI).applyfunc(sp.simplify)}


# --- the print, and how we read it ----------------------------------------------------
def printed_stiffness(kt: dict | None = None) -> sp.Matrix:
    """Eq. (3) as we read it, in terms of the (complex) mount stiffnesses ``kt[k]``.

    The OCR writes minus signs as U+FFFD and flattens the upper triangle row by row:
    row 1: k1+k2, 0, -k1, -k2, k2 ls2 - k1 ls1, 0; row 2: k3+k4+kb1+kb2, -k3, -k4, 0,
    k4 ls2 - k3 ls1 + kb2 lr2 - kb1 lr1; row 3: k1+k3, 0, k1 ls1, k3 ls1; row 4: k2+k4,
    -k2 ls2, -k4 ls2; row 5: k1 ls1^2 + k2 ls2^2, 0; row 6: k3 ls1^2 + k4 ls2^2 + kb1 lr1^2 +
    kb2 lr2^2; "symmetric" below.
    """
    kt = kt or {}
    c1, c2, c3, c4, b1, b2 = (kt.get(k, k) for k, _ in ELEMENTS)
    up = [
        [c1 + c2, 0, -c1, -c2, c2 * l_s2 - c1 * l_s1, 0],
        [None, c3 + c4 + b1 + b2, -c3, -c4, 0, c4 * l_s2 - c3 * l_s1 + b2 * l_r2 - b1 * l_r1],
        [None, None, c1 + c3, 0, c1 * l_s1, c3 * l_s1],
        [None, None, None, c2 + c4, -c2 * l_s2, -c4 * l_s2],
        [None, None, None, None, c1 * l_s1 ** 2 + c2 * l_s2 ** 2, 0],
        [None, None, None, None, None, c3 * l_s1 ** 2 + c4 * l_s2 ** 2 + b1 * l_r1 ** 2 + b2 * l_r2 ** 2],
    ]
    return sp.Matrix(6, 6, lambda i, j: up[i][j] if j >= i else up[j][i])


PRINTED_M = sp.diag(m_1, m_2, m_3, m_4, I_y1, I_y2)  # eq. (2)
PRINTED_B = sp.Matrix([[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1], [d, 0, 0], [0, 0, 0]])  # W and F of eq. (1)

omega = sp.Symbol("omega", positive=True)


def printed_kappa_prime_symmetric() -> sp.Matrix:
    """Eq. (A.1) as we read it: kappa' = (-omega^2 M + K_complex) Pi for the symmetric system.

    Symbols: k_m1, k_m3, k_b1 stand for the complex stiffnesses; l_s = l_s1, l_r = l_r1,
    I_1 = I_y1.  Rows 2 and 6 print m_1 and I_1 where the receiver's m_2 and I_y2 belong:
    equal under the symmetry (m_2 = m_1, I_y2 = I_y1), so no correction.
    """
    ls, lr, w2 = l_s1, l_r1, omega ** 2
    a = k_m1 - w2 * m_1 / 2
    b = k_m3 + k_b1 - w2 * m_1 / 2
    c = k_m1 + k_m3 - w2 * m_3
    e = k_m1 * ls - w2 * I_y1 / (2 * ls)
    g = k_m3 * ls + k_b1 * lr ** 2 / ls - w2 * I_y1 / (2 * ls)
    return sp.Matrix([
        [a, a, -k_m1, -k_m1, 0, 0],
        [0, 0, -k_m3, -k_m3, b, b],
        [-k_m1, 0, c, 0, -k_m3, 0],
        [0, -k_m1, 0, c, 0, -k_m3],
        [-e, e, k_m1 * ls, -k_m1 * ls, 0, 0],
        [0, 0, k_m3 * ls, -k_m3 * ls, -g, g],
    ])


def symmetric_substitution() -> dict:
    """Symbol map imposing the seed's symmetry (Sec. 5) on symbolic matrices."""
    return {SYM[target]: SYM[source] for target, source in SYMMETRY.items()}


@dataclass(frozen=True)
class PrintReading:
    where: str
    reading: str


PRINT_READINGS: tuple[PrintReading, ...] = (
    PrintReading("eq. (3)", "U+FFFD read as a minus sign; matrix flattened row by row (upper triangle, "
                 "'symmetric'); row 3's 'k_m1 l_s1  k_m3 l_s1' carry no sign: read +, as the derivation gives; "
                 "read this way every entry agrees with both derivations"),
    PrintReading("eq. (1)", "W = {w1 0 0 0 w1 d 0}: the superscript z of w^z_1 is split across lines; "
                 "the +w1*d moment puts w1 on the path-2 side of the source CoM (x = -d)"),
    PrintReading("eq. (4)", "Pi is lost in the text extraction; rebuilt as the inverse of the attachment "
                 "map q' = T q (xi_m1 = eps - l_s1 theta, xi_m2 = eps + l_s2 theta), confirmed by eq. (A.1)"),
    PrintReading("eq. (5)", "M' = M Pi, K' = K Pi (not Pi^T M Pi): the seed substitutes q = Pi q' without "
                 "premultiplying, so H' = [kappa Pi]^-1 acts on the inertial force vector F + W"),
    PrintReading("eq. (A.1)", "rows 2 and 6 print m_1 and I_1 for the receiver's m_2 and I_y2 (equal under "
                 "the symmetry); the 0.5 omega^2 and omega^2 I_1 / (2 l_s) terms are Pi's 1/2 and 1/(2 l_s)"),
    PrintReading("eq. (A.3)", "'Subsisting' is 'substituting'; the 5x5 is the minor M_32 of kappa' "
                 "(row 3, column 2 deleted) and -M_32 = det(kappa') H'_23 (tested)"),
    PrintReading("eqs. (A.12), (A.16)", "the OCR drops the opening of a big parenthesis and keeps its closing "
                 "'!': alpha_B2 = 2 (I1/(ls^2 m1) + lr^2/ls^2 - 1 - lr^2 m1/I1), alpha_C3 = 2 (I1/(ls^2 m1) + "
                 "ls^2 m1/I1 - 2); read without the parenthesis (A.7) and (A.8) disagree with the model, read with "
                 "it (A.6)-(A.8) agree exactly (tested)"),
    PrintReading("eq. (A.9)", "print error: the 4 k_m1 (k_m3)^2 alpha_D2 term of Im{D_lambda} lacks a factor "
                 "l_s^2 / l_r^2 (the other four terms and the prefactor 4 l_s^4 l_r^2 / (I_1 - l_s^2 m_1)^3 "
                 "m_1/m_3 are right); invisible only if l_s = l_r.  (A.10) with (A.22) is right as printed"),
    PrintReading("eqs. (A.23)-(A.25)", "two print errors: the same missing l_s^2 / l_r^2 on every k_m1 (k_m3)^2 "
                 "alpha_D2 and k_m1 k_m3 alpha_D2 term (as in A.9), and the lambda_t term of A_eta needs "
                 "2 l_s^2 / (I_1 - l_s^2 m_1), not l_s^2 / (I_1 - l_s^2 m_1); 'm1m3' is m_1/m_3 throughout; "
                 "with these Re{Lambda} = A_eta eta^2 + B_eta eta + C_eta exactly (tested)"),
    PrintReading("eq. (6)", "c = eta k / omega (flattened fraction)"),
    PrintReading("eqs. (22)-(23)", "|.| bars flattened; (23) is the inverse of the 2x2 system (22) (tested)"),
    PrintReading("Table 1 / Sec. 5", "symmetric Omega_n = 2 pi {86 119 249 310 1534 1558} rad/s"),
)


@dataclass(frozen=True)
class Table2Correction:
    parameter: str
    printed: str
    used: str
    reason: str


TABLE2_CORRECTIONS: tuple[Table2Correction, ...] = (
    Table2Correction(
        "k_m1", "5.46(1 + i0.034) kN/mm", "5.64(1 + i0.034) kN/mm",
        "digit transposition: with 5.46 the path-1 stack modes are 1523 Hz (Table 1: 1546) and, symmetric, "
        "1512/1535 Hz (Sec. 5: 1534/1558) and 248.3 Hz rounds to 248 (Sec. 5: 249); a scan of k_m1 over "
        "5.58..5.70 kN/mm matches all of them only at 5.64, which also gives the Sec. 6 transitional "
        "values (eta_m3)_t = 0.6802 at 300.71 Hz (seed 0.6803, 300.71) and 1.468 at 200.8 Hz (seed 1.468, "
        "200.8), where 5.46 gives 0.674 at 300.0 Hz and 1.492 at 201.1 Hz"),
)


# --- Appendix A: numerator dynamics of H'_23 (symmetric system) ------------------------
lam = sp.Symbol("lambda", positive=True)  # lambda = omega^2 (eq. A.5)


def appendix_lambda() -> sp.Poly:
    """Lambda(lambda) of eq. (A.4): -M_32(kappa') * 4 l_s^2 / (m_1 m_3 I_1 (l_s^2 m_1 - I_1)).

    Built from our reading of (A.1); k_m1, k_m3, k_b1 stand for complex stiffnesses
    (substitute k (1 + i eta) for the imaginary parts of (A.6)-(A.8)).
    """
    kp = printed_kappa_prime_symmetric().subs(omega ** 2, lam)
    minor = kp.minor_submatrix(2, 1).det(method="berkowitz")
    scale = 4 * l_s1 ** 2 / (m_1 * m_3 * I_y1 * (l_s1 ** 2 * m_1 - I_y1))
    return sp.Poly(sp.expand(-minor * scale), lam)


def _alphas() -> dict[str, sp.Expr]:
    """The constants alpha of eqs. (A.11)-(A.22) as read (l_s = l_s1, l_r = l_r1, I_1 = I_y1)."""
    ls, lr, m1, m3, I1 = l_s1, l_r1, m_1, m_3, I_y1
    R, qq, mu, x = lr ** 2 / ls ** 2, ls ** 2 * m1 / I1, m1 / m3, I1 / (ls ** 2 * m1)
    g = I1 ** 2 / (ls ** 2 * lr ** 2 * m1 * m3)
    a = {
        "B1": I1 / (ls ** 2 * m3) - m1 / m3,  # (A.11)
        "B2": 2 * (I1 / (ls ** 2 * m1) + lr ** 2 / ls ** 2 - 1 - lr ** 2 * m1 / I1),  # (A.12), see PRINT_READINGS
        "B3": 2 * I1 / (ls ** 2 * m1) + I1 / (ls ** 2 * m3) - 2 * ls ** 2 * m1 / I1 - m1 / m3,  # (A.13)
        "C1": g + 2 * I1 / (lr ** 2 * m1) - I1 / (lr ** 2 * m3) + 2 / R * qq + mu * qq / R - 4 / R - mu / R,  # (A.14)
        "C2": g - 2 * I1 / (lr ** 2 * m3) + I1 / (ls ** 2 * m3) + mu * qq + mu / R - 2 * mu,  # (A.15)
        "C3": 2 * (I1 / (ls ** 2 * m1) + qq - 2),  # (A.16), see PRINT_READINGS
        "C4": g + mu * qq / R - I1 / (lr ** 2 * m3) - mu / R,  # (A.17)
        "C5": (2 * I1 / (ls ** 2 * m1) * (1 + m1 / (2 * m3) + 1 / R - mu / R) + g
               + 2 * qq * (1 / R + 1 + m1 / (2 * m3)) + mu / R - 2 * (2 / R + mu + 2)),  # (A.18)
        "D1": x ** 2 - 2 * x + 1 - I1 / (lr ** 2 * m1) + 2 / R - 1 / (R * x),  # (A.19)
        "D2": x ** 2 - 3 * x + 3 - 1 / x,  # (A.20)
        "E1": (x ** 2 - I1 ** 2 / (ls ** 2 * lr ** 2 * m1 ** 2) + 3 * I1 / (lr ** 2 * m1) - 3 * x
               + 1 / (R * x) - 1 / x + 3 - 3 / R),  # (A.22)
    }
    a["D3"] = (1 + 1 / R) * a["D2"]  # (A.21)
    return a


def printed_appendix_imaginary_parts(corrected: bool = True) -> dict[str, sp.Expr]:
    """Im{A..E_lambda} of eqs. (A.6)-(A.10), as read; ``corrected`` applies the (A.9) fix.

    Lambda = A l^4 - B l^3 + C l^2 - D l + E (A.5).  l_s = l_s1, l_r = l_r1, I_1 = I_y1.
    """
    ls, lr, m1, m3, I1 = l_s1, l_r1, m_1, m_3, I_y1
    k1, k3, kb, e1, e3, eb = k_m1, k_m3, k_b1, eta_m1, eta_m3, eta_b1
    a = _alphas()
    D0 = I1 - ls ** 2 * m1
    fix = ls ** 2 / lr ** 2 if corrected else 1  # PRINT_READINGS "eq. (A.9)"
    return {
        "A": k1 * e1,  # (A.6)
        "B": ls ** 2 / D0 * k1 * (
            k1 * a["B1"] * 2 * e1 + kb * a["B2"] * (e1 + eb) + k3 * a["B3"] * (e1 + e3)),  # (A.7)
        "C": 2 * ls ** 2 * lr ** 2 / D0 ** 2 * k1 * (
            k3 ** 2 * a["C1"] * (e1 + 2 * e3 - e1 * e3 ** 2) + k1 * kb * a["C2"] * (2 * e1 + eb - e1 ** 2 * eb)
            + kb ** 2 * a["C3"] * (e1 + 2 * eb - e1 * eb ** 2) + k1 * k3 * a["C4"] * (2 * e1 + e3 - e1 ** 2 * e3)
            + k3 * kb * a["C5"] * (e1 + e3 + eb - e1 * e3 * eb)),  # (A.8)
        "D": 4 * ls ** 4 * lr ** 2 / D0 ** 3 * m1 / m3 * k1 * (
            k3 ** 2 * kb * a["D1"] * (e1 + e3 * (2 - e1 * e3 - 2 * e1 * eb - e3 * eb) + eb)
            + 4 * k1 * k3 ** 2 * fix * a["D2"] * (e1 + e3 * (1 - e1 ** 2 - e1 * e3))
            + k3 * kb ** 2 * a["D2"] * (e1 + e3 + eb * (2 - 2 * e1 * e3 - e1 * eb - e3 * eb))
            + 2 * k1 * kb ** 2 * a["D2"] * (e1 + eb * (1 - e1 ** 2 - e1 * eb))
            + k1 * k3 * kb * a["D3"] * (e1 * (2 - e1 * e3 - e1 * eb - 2 * e3 * eb) + e3 + eb)),  # (A.9)
        "E": 8 * ls ** 6 * lr ** 2 / D0 ** 4 * m1 / m3 * k1 ** 2 * k3 ** 2 * kb * a["E1"] * (
            e3 ** 2 * (e1 ** 2 * eb - 2 * e1 - eb) + 2 * e3 * (1 - e1 ** 2 - 2 * e1 * eb)
            + (2 * e1 + eb - e1 ** 2 * eb)),  # (A.10)
    }


def printed_appendix_real_parts(corrected: bool = True) -> dict[str, sp.Expr]:
    """A_eta, B_eta, C_eta of eqs. (A.23)-(A.25) (functions of lambda_t = :data:`lam`), as read.

    Re{Lambda} = A_eta eta_m3^2 + B_eta eta_m3 + C_eta (eq. 31).  ``corrected`` applies the
    fixes of PRINT_READINGS "eqs. (A.23)-(A.25)".
    """
    ls, lr, m1, m3, I1 = l_s1, l_r1, m_1, m_3, I_y1
    k1, k3, kb, e1, eb, lt = k_m1, k_m3, k_b1, eta_m1, eta_b1, lam
    a = _alphas()
    D0, mu = I1 - ls ** 2 * m1, m1 / m3
    fix = ls ** 2 / lr ** 2 if corrected else 1
    two = 2 if corrected else 1
    A_eta = 2 * ls ** 2 * lr ** 2 / D0 ** 2 * k1 * k3 ** 2 * (
        -lt ** 2 * a["C1"]
        + two * ls ** 2 / D0 * mu * lt * (kb * a["D1"] * (1 - e1 * eb) + 2 * k1 * fix * a["D2"] * (1 - e1 ** 2))
        + 4 * ls ** 4 / D0 ** 2 * mu * k1 * kb * a["E1"] * (e1 ** 2 + 2 * e1 * eb - 1))  # (A.23)
    B_eta = ls ** 2 / D0 * k1 * k3 * (
        lt ** 3 * a["B3"] * e1
        - 2 * lr ** 2 / D0 * lt ** 2 * (2 * k3 * a["C1"] * e1 + 2 * k1 * a["C4"] * e1 + kb * a["C5"] * (e1 + eb))
        + 4 * ls ** 2 * lr ** 2 / D0 ** 2 * mu * lt * (
            2 * k3 * kb * a["D1"] * (e1 + eb) + kb ** 2 * a["D2"] * (e1 + 2 * eb - e1 * eb ** 2)
            + 8 * k1 * k3 * fix * a["D2"] * e1 + k1 * kb * a["D3"] * (2 * e1 + eb - e1 ** 2 * eb))
        + 16 * ls ** 4 * lr ** 2 / D0 ** 3 * mu * k1 * k3 * kb * a["E1"] * (e1 ** 2 * eb - 2 * e1 - eb))  # (A.24)
    C_eta = k1 * (
        lt ** 4
        + ls ** 2 / D0 * lt ** 3 * (k1 * a["B1"] * (e1 ** 2 - 1) + kb * a["B2"] * (e1 * eb - 1) - k3 * a["B3"])
        + 2 * ls ** 2 * lr ** 2 / D0 ** 2 * lt ** 2 * (
            k3 ** 2 * a["C1"] + k1 * kb * a["C2"] * (1 - e1 ** 2 - 2 * e1 * eb)
            + kb ** 2 * a["C3"] * (1 - 2 * e1 * eb - eb ** 2) + k1 * k3 * a["C4"] * (1 - e1 ** 2)
            + k3 * kb * a["C5"] * (1 - e1 * eb))
        + 4 * ls ** 4 * lr ** 2 / D0 ** 3 * mu * lt * (
            k3 ** 2 * kb * a["D1"] * (e1 * eb - 1) + 2 * k1 * k3 ** 2 * fix * a["D2"] * (e1 ** 2 - 1)
            + k3 * kb ** 2 * a["D2"] * (2 * e1 * eb + eb ** 2 - 1)
            + k1 * kb ** 2 * a["D2"] * (e1 ** 2 + 4 * e1 * eb + eb ** 2 - e1 ** 2 * eb ** 2 - 1)
            + k1 * k3 * kb * a["D3"] * (e1 ** 2 + 2 * e1 * eb - 1))
        + 8 * ls ** 6 * lr ** 2 / D0 ** 4 * mu * k1 * k3 ** 2 * kb * a["E1"] * (1 - e1 ** 2 - 2 * e1 * eb))  # (A.25)
    return {"A_eta": A_eta, "B_eta": B_eta, "C_eta": C_eta}


def sweep_quantities() -> dict:
    """The rig's own sweep quantities (``avis_design.sweep`` hook): ``L2``, the seed's insertion loss."""
    from derivations.two_path_analysis import InsertionLoss

    return {"L2": InsertionLoss}
