"""Design ``mu`` for ``tcn25`` (seed 001): 2-DOF (z, theta_x) mu-synthesis from an FRF set.

Seed 001 designs a 2-DOF (z, theta_x = phi) controller by mu-synthesis with the
uncertainty "fitted difference between model and FRF" and reports almost 20 dB less
disturbance around the suspension resonance; its recommendation is to take the
nominal model and the uncertainty weight from a *set* of FRFs (average fitted as
nominal, maximum deviation fitted as weight).  That is what this design does:

1. **FRF set** (the "measurements"): the 2-DOF model (other coordinates locked,
   :func:`derivations.tcn25.reduced_model`) from logical force/torque
   ``u = [F_z, M_phi]`` to logical velocity ``[z', phi']`` at ``n_frf`` random parameter
   sets (vertical stiffnesses +-``stiffness_range``, dampings +-``damping_range``,
   m and Ixx +-``mass_range``), each with a flexible mode the nominal model lacks
   (assumed: top-plate bending at ``flex_hz`` +-10 %, 2 % damping, modal mass
   ``flex_modal_mass``, shape [1 m, 1.5 rad] per unit modal coordinate).
2. **Nominal**: ``nominal="model"`` (default): the rigid-body model at the nominal
   parameters (the thesis' nominal; it is within 13 % of the set's average);
   ``nominal="fit"``: common-denominator fit of the average of the rigid-body FRFs
   (:func:`~avis_design.robust.uncertainty.fit_frd`, order 4, strictly proper) -- the
   seed's recommendation, but an order-4 fit of an average of 12 shifted resonances is
   poor (up to ~60-90 % error at the peaks), so it is not the default.
3. **Uncertainty** (:func:`~avis_design.robust.uncertainty.ucover`, two full 2x2 blocks):
   parameter spread as *inverse* input-multiplicative ``G0 (I + W1 D1)^-1`` (covers the
   spread of the rigid FRFs about the nominal; a dynamic-stiffness perturbation, which
   high loop gain tolerates); the flexible mode as input-multiplicative
   ``(I + W2 D2)`` (covers each FRF's deviation from its own rigid-body model).
4. **Performance**: floor velocity -> payload velocity (transmissibility, z and phi)
   weighted by a band-pass ``W_P`` around the suspension modes, control effort
   ``W_u u`` (rising above 30 Hz), geophone noise ``W_n n``.
5. **mu-synthesis** (:func:`~avis_design.robust.musyn.musyn`), then order reduction
   of the controller (balanced truncation; the closed loop and mu are re-checked).
6. **Export**: logical velocities from geophones sz1, sz2, sz3 (least squares of their
   Cv rows), logical wrench to motors az1..az4 (minimum-norm ``pinv`` of their B
   columns): a :class:`~avis_design.controller.Controller` ``[sz1 sz2 sz3] -> [az1..az4]``.
   Closed loop checked on the *mechanical* model (poles) and the transmissibility
   floor ``z0 -> z`` compared with the passive one at the suspension resonance.
"""
from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from avis_design.closed_loop import close_loop, pole_summary
from avis_design.controller import Controller, Signal
from avis_design.designs.base import DesignResult, register
from avis_design.robust.musyn import musyn
from avis_design.robust.mussv import mussv
from avis_design.robust.uncertainty import fit_frd, freqresp, ucover
from avis_design.synthesis import is_stable, lft_lower

SENSORS = ("sz1", "sz2", "sz3")
ACTUATORS = ("az1", "az2", "az3", "az4")
COORDS = ("z", "phi")


# ------------------------------------------------------------------------- plants
def logical_2dof(red, floor: bool = False, leak_rad_s: float = 2 * np.pi * 0.01, **overrides) -> control.StateSpace:
    """``[v0 (floor z0', phi0')]?, u (F_z, M_phi)`` -> ``[z', phi']`` of the 2-DOF model.

    With ``floor=True`` the floor velocity enters through ``K0 x0 + D0 x0'`` with the floor
    position a *leaky* integral of its velocity (pole at ``-leak_rad_s``, so the plant is
    stable; transmissibility unchanged above ~10 ``leak_rad_s``).
    """
    num = red.numeric(**overrides)
    Mi = np.linalg.inv(num.M)
    Z, I = np.zeros((2, 2)), np.eye(2)
    if not floor:
        A = np.block([[Z, I], [-Mi @ num.K, -Mi @ num.D]])
        return control.ss(A, np.vstack([Z, Mi]), np.hstack([Z, I]), Z,
                          inputs=["u_z", "u_phi"], outputs=["z_dot", "phi_dot"])
    A = np.block([[Z, I, Z], [-Mi @ num.K, -Mi @ num.D, Mi @ num.K0], [Z, Z, -leak_rad_s * I]])
    B = np.block([[Z, Z], [Mi @ num.D0, Mi], [I, Z]])
    C = np.hstack([Z, I, Z])
    return control.ss(A, B, C, np.zeros((2, 4)), inputs=["z0_dot", "phi0_dot", "u_z", "u_phi"],
                      outputs=["z_dot", "phi_dot"])


def flexible_mode(f_hz: float, zeta: float = 0.02, modal_mass: float = 2000.0, shape=(1.0, 1.5)) -> control.StateSpace:
    """Velocity response of one flexible mode to the logical wrench: ``phi phi^T s / (m_f (s^2 + 2 zeta w s + w^2))``."""
    w = 2 * np.pi * f_hz
    phi = np.asarray(shape, float)[:, None]
    A = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    B = np.array([[0.0], [1.0 / modal_mass]]) @ phi.T
    C = phi @ np.array([[0.0, 1.0]])
    return control.ss(A, B, C, np.zeros((2, 2)))


@dataclass
class FrfSet:
    omega: np.ndarray
    rigid: np.ndarray  # (N, nw, 2, 2) rigid-body model at the perturbed parameters
    measured: np.ndarray  # (N, nw, 2, 2) with the flexible mode
    overrides: list
    flex_hz: list
    flex_modal_mass: float


def frf_set(red, *, n_frf: int = 12, seed: int = 1, stiffness_range: float = 0.2, damping_range: float = 0.3,
            mass_range: float = 0.1, flex_hz: float = 60.0, flex_modal_mass: float = 2000.0,
            omega=None) -> FrfSet:
    """The perturbed-rig FRF set (logical 2x2, see the module docstring)."""
    omega = np.logspace(np.log10(2 * np.pi * 0.3), np.log10(2 * np.pi * 300), 120) if omega is None else omega
    rng = np.random.default_rng(seed)
    vals = red.values
    rig_, meas, ovs, fls = [], [], [], []
    for _ in range(n_frf):
        ov = {}
        for k in ("k13", "k23", "k33", "k43"):
            ov[k] = vals[k] * (1 + stiffness_range * rng.uniform(-1, 1))
        for k in ("b13", "b23", "b33", "b43", "b12", "b22", "b32", "b42"):
            ov[k] = vals[k] * (1 + damping_range * rng.uniform(-1, 1))
        for k in ("m", "Ixx"):
            ov[k] = vals[k] * (1 + mass_range * rng.uniform(-1, 1))
        G = logical_2dof(red, **ov)
        fl = flex_hz * (1 + 0.1 * rng.uniform(-1, 1))
        F = flexible_mode(fl, modal_mass=flex_modal_mass)
        fls.append(fl)
        Gf = freqresp(G, omega)
        rig_.append(Gf)
        meas.append(Gf + freqresp(F, omega))
        ovs.append(ov)
    return FrfSet(omega, np.array(rig_), np.array(meas), ovs, fls, flex_modal_mass)


def _bandpass(gain, f_hz, zeta=1.0):
    w = 2 * np.pi * f_hz
    return control.tf2ss(control.tf([gain * 2 * zeta * w, 0.0], [1.0, 2 * zeta * w, w * w]))


def _lead(dc, f1_hz, f2_hz):
    w1, w2 = 2 * np.pi * f1_hz, 2 * np.pi * f2_hz
    return control.tf2ss(control.tf([dc / w1, dc], [1.0 / w2, 1.0]))


def _diag(*systems):
    return control.ss(control.append(*systems))


def floor_force(red, leak_rad_s: float = 2 * np.pi * 0.01) -> control.StateSpace:
    """``Z_f(s) = D0 + K0 / (s + leak)``: force/torque on (z, phi) per floor velocity."""
    num = red.numeric()
    nf = num.K0.shape[1]
    return control.ss(-leak_rad_s * np.eye(nf), np.eye(nf), num.K0, num.D0)


def generalized_plant(G0, W1, W2, Zf, *, wp_gain=0.9, wp_hz=2.8, wu=(1e-5, 1e-4), wn=0.01):
    """P: inputs ``[w1(2), w2(2), v0(2), n(2), u(2)]``, outputs ``[z1(2), z2(2), e(2), eu(2), y(2)]``.

    ``u_p = u + W2 w2 + Z_f v0 - W1 w1`` (z1 = u_p, z2 = u), ``v = G0 u_p``: the floor acts
    through the isolators, i.e. as a force *inside* the dynamic-stiffness perturbation
    ``G0 (I + W1 D1)^-1`` (the passive path is perturbed like the actuator path);
    ``e = W_P v``, ``eu = W_u u``, ``y = v + W_n n``.  blk = [[2,2],[2,2],[4,4]].
    """
    W1 = _diag(W1, W1) if W1.ninputs == 1 else W1
    W2 = _diag(W2, W2) if W2.ninputs == 1 else W2
    WP = _diag(_bandpass(wp_gain, wp_hz), _bandpass(wp_gain, wp_hz))
    WU = _diag(_lead(wu[0], 30.0, 3000.0), _lead(wu[1], 30.0, 3000.0))
    sig = lambda name: [f"{name}[{i}]" for i in range(2)]  # noqa: E731
    ss = control.ss
    blocks = [
        ss(W1.A, W1.B, W1.C, W1.D, inputs=sig("w1"), outputs=sig("W1w1"), name="W1"),
        ss(W2.A, W2.B, W2.C, W2.D, inputs=sig("w2"), outputs=sig("W2w2"), name="W2"),
        ss(G0.A, G0.B, G0.C, G0.D, inputs=sig("up"), outputs=sig("vG"), name="G0"),
        ss(Zf.A, Zf.B, Zf.C, Zf.D, inputs=sig("v0"), outputs=sig("Ff"), name="Zf"),
        ss(WP.A, WP.B, WP.C, WP.D, inputs=sig("v"), outputs=sig("e"), name="WP"),
        ss(WU.A, WU.B, WU.C, WU.D, inputs=sig("u"), outputs=sig("eu"), name="WU"),
        control.summing_junction(["u", "W2w2", "-W1w1", "Ff"], "up", dimension=2, name="sum_up"),
        ss([], [], [], np.eye(2), inputs=sig("u"), outputs=sig("uz"), name="pass_u"),
        ss([], [], [], np.eye(2), inputs=sig("vG"), outputs=sig("v"), name="pass_v"),
        ss([], [], [], wn * np.eye(2), inputs=sig("n"), outputs=sig("Wn"), name="Wn"),
        control.summing_junction(["v", "Wn"], "y", dimension=2, name="sum_y"),
    ]
    inputs = sig("w1") + sig("w2") + sig("v0") + sig("n") + sig("u")
    outputs = sig("up") + sig("uz") + sig("e") + sig("eu") + sig("y")
    P = control.interconnect(blocks, inplist=inputs, outlist=outputs, inputs=inputs,
                             outputs=[f"z1[{i}]" for i in range(2)] + [f"z2[{i}]" for i in range(2)]
                             + sig("e") + sig("eu") + sig("y"), check_unused=False)
    P = control.ss(P.A, P.B, P.C, P.D)
    return P, [[2, 2], [2, 2], [4, 4]]


def _reduce(K, P, nmeas, ncon, blk, omega, mu_full, order, tol=0.05, tries=3):
    """Balanced truncation of K to ``order`` states (then ``order + 4``, ...: ``tries``
    candidates): the first whose closed loop is stable and whose peak mu (Osborne upper
    bound on ``omega``) grows by at most ``tol`` (relative); else K itself."""
    for r in range(order, order + 4 * tries, 4):
        if r >= K.nstates:
            break
        try:
            Kr = control.balred(K, r, method="truncate")
        except Exception:  # pragma: no cover - slycot failure: keep the full controller
            continue
        CL = lft_lower(P, Kr, nmeas, ncon)
        if not is_stable(CL):
            continue
        m = float(np.max(mussv(freqresp(CL, omega), blk, compute_lower=False, method="osborne").upper))
        if m <= mu_full * (1 + tol):
            return control.ss(Kr.A, Kr.B, Kr.C, Kr.D), m
    return K, mu_full


# -------------------------------------------------------------------------- design
@register("tcn25", "mu")
def tcn25_mu(rig, *, n_frf: int = 12, max_iter: int = 4, fit_order: int = 2, n_omega: int = 60,
             reduce_order: int = 12, wp_gain: float = 0.5, seed: int = 1, verbose: bool = False,
             nominal: str = "model", weight_order: int = 4, flex_modal_mass: float = 2000.0,
             mu_method: str = "osborne", flex_hz: float = 60.0, model=None) -> DesignResult:
    """2-DOF (z, theta_x) mu-synthesis of seed 001 (see the module docstring)."""
    from derivations import tcn25 as d

    full = model or rig.derive("kane")
    red = d.reduced_model(full, COORDS)
    data = frf_set(red, n_frf=n_frf, seed=seed, flex_modal_mass=flex_modal_mass, flex_hz=flex_hz)
    w = data.omega
    if nominal == "fit":
        G0 = fit_frd(w, data.rigid.mean(axis=0), 4, strictly_proper=True)
    else:
        G0 = logical_2dof(red)
    cov1 = ucover(w, data.rigid, nominal=G0, kind="inverse_input", weight_order=weight_order)
    cov2 = ucover(w, data.measured, nominal=G0, kind="input", weight_order=weight_order, reference=data.rigid)
    P, blk = generalized_plant(G0, cov1.weight, cov2.weight, floor_force(red), wp_gain=wp_gain)
    # log grid plus points on the lightly damped peaks (suspension modes, flexible mode)
    fm = red.modes().frequencies_hz
    extra_hz = np.concatenate([np.linspace(0.8 * fm.min(), 1.25 * fm.max(), n_omega // 4),
                               np.linspace(0.85 * flex_hz, 1.15 * flex_hz, n_omega // 4)])
    omega = np.unique(np.concatenate([np.logspace(np.log10(2 * np.pi * 0.1), np.log10(2 * np.pi * 1000),
                                                  n_omega - 2 * (n_omega // 4)), 2 * np.pi * extra_hz]))
    res = musyn(P, blk, 2, 2, omega=omega, max_iter=max_iter, fit_order=fit_order, verbose=verbose,
                dense_factor=3, mussv_options={"method": mu_method, "compute_lower": mu_method == "lmi"})
    Klog, mu_red = _reduce(res.K, P, 2, 2, blk, res.omega, float(res.history[res.best_iteration - 1].mu_peak),
                           reduce_order)
    CLr = lft_lower(P, Klog, 2, 2)
    # certified upper bound of the exported (reduced) controller on the dense grid, and a lower
    # bound (power iteration) so the report can show how tight it is
    mu_dense = mussv(freqresp(CLr, res.omega_dense), blk, method=mu_method, n_starts=2, refine=False)
    mu_check = float(np.max(mu_dense.upper))

    # --- physical controller: geophones sz* -> motors az*
    num = red.numeric()
    sens = {s.name: i for i, s in enumerate(red.sensors)}
    Cv = num.sensors_v[[sens[s] for s in SENSORS]]  # 3 x 2: s = Cv q'
    Sls = np.linalg.pinv(Cv)  # q' = Sls s
    act = [red.inputs.index(a) for a in ACTUATORS]
    Apinv = np.linalg.pinv(num.B[:, act])  # a = Apinv u
    Kp = control.ss(Klog.A, Klog.B @ Sls, Apinv @ Klog.C, Apinv @ Klog.D @ Sls)
    vals = red.values
    ctrl = Controller(Kp, "mu", rig.id,
                      tuple(Signal(s, "m/s", f"geophone {s} (velocity-calibrated)") for s in SENSORS),
                      tuple(Signal(a, "V", f"motor {a} drive") for a in ACTUATORS), {})

    # --- independent check on the mechanical model
    plant = red.to_statespace(outputs=[*COORDS, *SENSORS], floor="displacement", inputs=ACTUATORS)
    cl = close_loop(plant, [ctrl], outputs=list(COORDS), exogenous=list(red.floor_inputs))
    f = np.logspace(-1, 2, 600)
    iz = list(red.floor_inputs).index("z0")
    Tp = np.abs(freqresp(plant[COORDS.index("z"), len(ACTUATORS) + iz], 2 * np.pi * f)[:, 0, 0])
    Tc = np.abs(freqresp(cl[0, cl.input_labels.index("z0")], 2 * np.pi * f)[:, 0, 0])
    k_res = int(np.argmax(Tp))
    band = (f > 0.5 * f[k_res]) & (f < 2.0 * f[k_res])
    iphi = list(red.floor_inputs).index("phi0")
    Tp_phi = np.abs(freqresp(plant[COORDS.index("phi"), len(ACTUATORS) + iphi], 2 * np.pi * f)[:, 0, 0])
    Tc_phi = np.abs(freqresp(cl[1, cl.input_labels.index("phi0")], 2 * np.pi * f)[:, 0, 0])
    kp = int(np.argmax(Tp_phi))
    # every member of the FRF set (perturbed rig + flexible mode), in closed loop with the
    # logical controller: stable?  (u = K v: the logical plant is G_i = rigid_i + flex_i)
    set_stable = True
    for ov, fl in zip(data.overrides, data.flex_hz):
        Gi = control.parallel(logical_2dof(red, **ov), flexible_mode(fl, modal_mass=data.flex_modal_mass))
        Acl = np.block([[Gi.A + Gi.B @ Klog.D @ Gi.C, Gi.B @ Klog.C], [Klog.B @ Gi.C, Klog.A]])
        set_stable &= bool(np.max(np.linalg.eigvals(Acl).real) < 0)
    figures = {
        "mu_robust_performance": float(mu_check),
        "frf_set_closed_loops_stable": bool(set_stable),
        "mu_full_order": float(res.mu),
        "musyn_history": [(h.iteration, round(h.gamma, 5), round(h.mu_peak, 5), list(h.fit_orders))
                          for h in res.history],
        "controller_states_full": int(res.K.nstates),
        "controller_states": int(Klog.nstates),
        "suspension_resonance_hz": float(f[k_res]),
        "passive_transmissibility_db_at_resonance": float(20 * np.log10(Tp[k_res])),
        "active_transmissibility_db_at_resonance": float(20 * np.log10(Tc[k_res])),
        "reduction_db_at_resonance": float(20 * np.log10(Tp[k_res] / Tc[k_res])),
        "reduction_db_peak_to_peak_band": float(20 * np.log10(Tp[band].max() / Tc[band].max())),
        "rot_resonance_hz": float(f[kp]),
        "rot_reduction_db_at_resonance": float(20 * np.log10(Tp_phi[kp] / Tc_phi[kp])),
        "uncertainty_weight_orders": [int(cov1.weight.nstates), int(cov2.weight.nstates)],
        "n_frf": int(n_frf),
    }
    ctrl = Controller(Kp, "mu", rig.id, ctrl.inputs, ctrl.outputs, dict(figures))
    curves = {"mu": {"f_hz": res.omega_dense / (2 * np.pi), "upper": np.asarray(mu_dense.upper),
                     "lower": np.asarray(mu_dense.lower), "what": "robust performance (reduced controller)"}}
    return DesignResult(rig.id, ctrl, pole_summary(plant), pole_summary(cl), figures, curves)
