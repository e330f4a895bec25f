"""Generalized plants ``P: [w; u] -> [z; y]`` for H-infinity design, from a rig's state space.

Who does what
-------------
* Our own code: the naming scheme, the checks (weights via
  :func:`avis_design.synthesis.weights.check_weight`; names; the ranks of ``D12`` and
  ``D21``) and the AVIS helper :func:`avis_plant`.
* python-control: ``interconnect`` does the block-diagram algebra on named signals; the
  rig's state space comes from :meth:`MechanicalModel.to_statespace`.

Structure built by :func:`generalized_plant`::

    w = [ w_<d> for d in disturbances ]  +  [ w_<u>_in for u in input_disturbances ]
        + [ n_<y> for y in noise ]
    u = the controls (rig inputs), named like the rig inputs
    rig inputs:  d = W_d w_d (exogenous rig inputs such as floor motion),
                 u_rig = u + W_ui w_ui (force disturbances entering with the actuators)
    z = [ z_<s> = W_s s for s in performance ]  +  [ z_<u> = W_u u for u in control_weights ]
    y = [ y + W_n n_y for y in measurements ], named like the rig outputs

``nmeas = len(measurements)``, ``ncon = len(controls)``; the controller of
:func:`~avis_design.synthesis.hinfsyn` then has inputs named like the rig outputs and
outputs named like the actuators (as :class:`~avis_design.controller.Controller` and
:func:`~avis_design.closed_loop.close_loop` want), with ``u = K y`` (positive LFT).
Units: those of the rig signals; weights are transfer functions (or numbers) from the
normalised exogenous signal to the physical one (``W_d``, ``W_n``) or from the physical
signal to the normalised performance output (``W_s``, ``W_u``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import control
import numpy as np

from avis_design import validate as _v
from avis_design.validate import InputError

from .norms import MAX_ENTRY
from .weights import WeightError, check_weight

__all__ = ["PlantError", "SignalNameError", "RankError", "GeneralizedPlant", "generalized_plant", "avis_plant"]


class PlantError(InputError):
    """A generalized plant that cannot be built (base class)."""


class SignalNameError(PlantError):
    """A signal name that does not connect to the rig; the message lists the available names."""


class RankError(PlantError):
    """``D12`` not full column rank or ``D21`` not full row rank (singular H-infinity problem)."""


@dataclass(frozen=True)
class GeneralizedPlant:
    """``P`` with its partition and signal lists (``P``'s input/output order)."""

    P: control.StateSpace
    nmeas: int
    ncon: int
    w: tuple[str, ...]
    u: tuple[str, ...]
    z: tuple[str, ...]
    y: tuple[str, ...]


def _weight(W, name: str) -> control.StateSpace:
    Wss = check_weight(W, name)
    if Wss.ninputs != 1 or Wss.noutputs != 1:
        raise WeightError(f"{name}: weights here are SISO (one per signal), got {Wss.noutputs}x{Wss.ninputs}")
    return Wss


def _block(Wss, inp: str, out: str, name: str) -> control.StateSpace:
    return control.ss(Wss.A, Wss.B, Wss.C, Wss.D, inputs=[inp], outputs=[out], name=name)


def _check_names(kind: str, names, available) -> None:
    bad = [n for n in names if n not in available]
    if bad:
        raise SignalNameError(f"{kind} {bad} not found; available: {list(available)}")


def generalized_plant(rig_ss: control.StateSpace, *, controls: Sequence[str], measurements: Sequence[str],
                      performance: Mapping[str, object], control_weights: Mapping[str, object],
                      disturbances: Mapping[str, object] = {}, input_disturbances: Mapping[str, object] = {},
                      noise: Mapping[str, object] = {}, check_ranks: bool = True) -> GeneralizedPlant:
    """Build ``P`` from the rig state space ``rig_ss`` (named inputs/outputs).

    Parameters
    ----------
    rig_ss : e.g. ``model.to_statespace(outputs=[...], floor="displacement")``.
    controls : rig inputs driven by the controller (u).
    measurements : rig outputs fed to the controller (y).
    performance : ``{rig output: W}``, z = W * output.
    control_weights : ``{control: W}``, z = W * u (needed for D12 full column rank).
    disturbances : ``{rig input: W}`` for exogenous rig inputs (floor motion...).
    input_disturbances : ``{control: W}``: force disturbances added to that actuator input.
    noise : ``{measurement: W}``: y = output + W n (needed for D21 full row rank).

    Every rig input must be a control or a disturbance (unused inputs are an error: say
    which is meant).  Raises :class:`SignalNameError`, :class:`WeightError` (improper /
    unstable weights) and :class:`RankError`, all ``ValueError``; a bad argument (``rig_ss``
    not a finite StateSpace, names not a sequence of strings, weights not a mapping, a
    non-bool ``check_ranks``) raises :class:`PlantError` naming it.
    """
    if not isinstance(rig_ss, control.StateSpace):
        raise PlantError(f"rig_ss: must be a control.StateSpace with named signals, got {type(rig_ss).__name__}",
                         "rig_ss")
    rig_ss = _v.lti(rig_ss, "rig_ss", max_abs=MAX_ENTRY, error=PlantError)
    controls = _v.string_list(controls, "controls", allow_empty=False, error=PlantError)
    measurements = _v.string_list(measurements, "measurements", allow_empty=False, error=PlantError)
    for label, m in (("performance", performance), ("control_weights", control_weights),
                     ("disturbances", disturbances), ("input_disturbances", input_disturbances), ("noise", noise)):
        if not isinstance(m, Mapping):
            raise PlantError(f"{label}: must be a mapping {{signal name: weight}}, got {type(m).__name__}", label)
    _v.boolean(check_ranks, "check_ranks", error=PlantError)
    rin, rout = list(rig_ss.input_labels), list(rig_ss.output_labels)
    _check_names("controls (rig inputs)", controls, rin)
    _check_names("disturbances (rig inputs)", list(disturbances), rin)
    _check_names("input_disturbances (controls)", list(input_disturbances), controls)
    _check_names("control_weights (controls)", list(control_weights), controls)
    _check_names("measurements (rig outputs)", measurements, rout)
    _check_names("performance (rig outputs)", list(performance), rout)
    _check_names("noise (measurements)", list(noise), measurements)
    both = set(controls) & set(disturbances)
    if both:
        raise PlantError(f"inputs {sorted(both)} are both controls and disturbances")
    unused = [i for i in rin if i not in controls and i not in disturbances]
    if unused:
        raise SignalNameError(f"rig inputs {unused} are neither controls nor disturbances; select actuators "
                              f"with to_statespace(inputs=...) or list them; controls: {controls}")
    if not performance:
        raise PlantError("give at least one performance output")

    rig = control.ss(rig_ss.A, rig_ss.B, rig_ss.C, rig_ss.D, inputs=[f"in__{i}" for i in rin],
                     outputs=[f"out__{o}" for o in rout], name="rig")
    systems = [rig]
    w_names, w_sig = [], []
    for d, W in disturbances.items():
        systems.append(_block(_weight(W, f"disturbance weight '{d}'"), f"w__{d}", f"in__{d}", f"Wd_{d}"))
        w_names.append(f"w_{d}")
        w_sig.append(f"w__{d}")
    for u in controls:
        if u in input_disturbances:
            systems.append(_block(_weight(input_disturbances[u], f"input disturbance weight '{u}'"),
                                  f"wu__{u}", f"dist__{u}", f"Wi_{u}"))
            systems.append(control.summing_junction([f"u__{u}", f"dist__{u}"], f"in__{u}", name=f"sum_{u}"))
            w_names.append(f"w_{u}_in")
            w_sig.append(f"wu__{u}")
        else:
            systems.append(control.summing_junction([f"u__{u}"], f"in__{u}", name=f"pass_{u}"))
    z_names, z_sig = [], []
    for o, W in performance.items():
        systems.append(_block(_weight(W, f"performance weight '{o}'"), f"out__{o}", f"z__{o}", f"Wp_{o}"))
        z_names.append(f"z_{o}")
        z_sig.append(f"z__{o}")
    for u, W in control_weights.items():
        systems.append(_block(_weight(W, f"control weight '{u}'"), f"u__{u}", f"zu__{u}", f"Wu_{u}"))
        z_names.append(f"z_{u}")
        z_sig.append(f"zu__{u}")
    y_sig = []
    n_names, n_sig = [], []
    for y in measurements:
        if y in noise:
            systems.append(_block(_weight(noise[y], f"noise weight '{y}'"), f"n__{y}", f"nn__{y}", f"Wn_{y}"))
            systems.append(control.summing_junction([f"out__{y}", f"nn__{y}"], f"y__{y}", name=f"meas_{y}"))
            n_names.append(f"n_{y}")
            n_sig.append(f"n__{y}")
            y_sig.append(f"y__{y}")
        else:
            y_sig.append(f"out__{y}")
    inplist = w_sig + n_sig + [f"u__{u}" for u in controls]
    outlist = z_sig + y_sig
    in_names = w_names + n_names + controls
    out_names = z_names + measurements
    P = control.interconnect(systems, inplist=inplist, outlist=outlist, inputs=in_names, outputs=out_names,
                             check_unused=False, name="P")
    P = control.ss(P.A, P.B, P.C, P.D, inputs=in_names, outputs=out_names, name="P")
    gp = GeneralizedPlant(P, len(measurements), len(controls), tuple(w_names + n_names), tuple(controls),
                          tuple(z_names), tuple(measurements))
    if check_ranks:
        _check_ranks(gp)
    return gp


def _check_ranks(gp: GeneralizedPlant) -> None:
    D = np.asarray(gp.P.D, dtype=float)
    p1, m1 = len(gp.z), len(gp.w)
    D12, D21 = D[:p1, m1:], D[p1:, :m1]
    s12 = np.linalg.svd(D12, compute_uv=False)
    if D12.shape[0] < D12.shape[1] or s12[-1] <= 1e-10 * max(1.0, s12[0]):
        missing = [u for j, u in enumerate(gp.u) if np.allclose(D12[:, j], 0)]
        raise RankError(f"D12 ({D12.shape[0]}x{D12.shape[1]}) is not full column rank: add a control weight with "
                        f"nonzero high-frequency gain for every control (no direct z for {missing or 'a combination'})")
    s21 = np.linalg.svd(D21, compute_uv=False)
    if D21.shape[1] < D21.shape[0] or s21[-1] <= 1e-10 * max(1.0, s21[0]):
        missing = [y for i, y in enumerate(gp.y) if np.allclose(D21[i], 0)]
        raise RankError(f"D21 ({D21.shape[0]}x{D21.shape[1]}) is not full row rank: add measurement noise with "
                        f"nonzero high-frequency gain on every measurement (none on {missing or 'a combination'})")


def avis_plant(model, *, payload: Sequence[str], measurements: Sequence[str], controls: Sequence[str],
               performance_weight, effort_weight, floor_weight=None, force_weight=None, noise_weight=None,
               **overrides) -> GeneralizedPlant:
    """AVIS goal: weighted transmissibility and compliance of the payload plus control effort.

    ``payload``: coordinates whose absolute displacement (m, rad) is the performance
    output, each weighted by ``performance_weight``.  Every weight argument is one weight
    for all signals or a mapping ``{signal name: weight}`` (floor inputs, controls,
    payload coordinates, measurements by their rig names).  Floor displacement on every floor
    input (``floor_weight``, m per unit w; transmissibility) and force disturbances on
    every control (``force_weight``, actuator units per unit w; compliance); ``None``
    leaves that channel out.  ``effort_weight`` on every control, ``noise_weight``
    (sensor units per unit n) on every measurement.  Rig inputs that are not controls
    are treated as force disturbances weighted by ``force_weight`` (e.g. the force of an
    internal motion stage), and are dropped if ``force_weight`` is None.
    The rig state space uses ``floor="displacement"`` (no floor integrator states, which
    would be uncontrollable), so measurements must be positions or velocities.
    ``payload``, ``measurements``, ``controls``: non-empty sequences of names (a bare
    string is refused: PlantError naming the argument).
    """
    payload = _v.string_list(payload, "payload", allow_empty=False, error=PlantError)
    measurements = _v.string_list(measurements, "measurements", allow_empty=False, error=PlantError)
    controls = _v.string_list(controls, "controls", allow_empty=False, error=PlantError)
    unknown = [c for c in controls if c not in model.inputs]
    if unknown:
        raise SignalNameError(f"controls {unknown} not found; available actuators: {list(model.inputs)}")
    other = [i for i in model.inputs if i not in controls]
    act = controls + (other if force_weight is not None else [])
    outs = list(dict.fromkeys([*payload, *measurements]))
    avail = model.output_names()
    _check_names("payload/measurement outputs", outs, avail)
    floor = "displacement" if floor_weight is not None else None
    rig_ss = model.to_statespace(outputs=outs, floor=floor, inputs=act, **overrides)
    per = _per
    disturbances = {f: per(floor_weight, f) for f in model.floor_inputs} if floor_weight is not None else {}
    disturbances.update({o: per(force_weight, o) for o in other} if force_weight is not None else {})
    return generalized_plant(
        rig_ss, controls=controls, measurements=measurements,
        performance={p: per(performance_weight, p) for p in payload},
        control_weights={c: per(effort_weight, c) for c in controls},
        disturbances=disturbances,
        input_disturbances={c: per(force_weight, c) for c in controls} if force_weight is not None else {},
        noise={m: per(noise_weight, m) for m in measurements} if noise_weight is not None else {},
    )


def _per(weight, name: str):
    """``weight[name]`` for a mapping (one weight per signal), else the weight itself."""
    if isinstance(weight, Mapping):
        if name not in weight:
            raise SignalNameError(f"no weight for signal '{name}'; the mapping has {list(weight)}")
        return weight[name]
    return weight
