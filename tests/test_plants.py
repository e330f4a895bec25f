"""Generalized plants from rig state spaces: structure, values, and the errors."""


import control
import numpy as np
import pytest

from avis_design.synthesis import WeightError, hinfsyn, makeweight
from avis_design.synthesis.plants import RankError, SignalNameError, avis_plant, generalized_plant



def _mass_spring():
    # m x'' + c x' + k x = F + k x0 + c x0'  (floor displacement x0); outputs x, x_dot
    m, c, k = 2.0, 4.0, 800.0
    A = np.array([[0, 1], [-k / m, -c / m]])
    B = np.array([[0, 0], [1 / m, 0]])
    # shifted velocity (x' - c/m x0) so that the floor enters without derivative
    B[0, 1], B[1, 1] = c / m, k / m - (c / m) ** 2
    C = np.array([[1, 0], [0, 1]])
    D = np.array([[0, 0], [0, c / m]])
    return control.ss(A, B, C, D, inputs=["F", "x0"], outputs=["x", "x_dot"]), (m, c, k)


def _plant(**kw):
    G, _ = _mass_spring()
    args = dict(controls=["F"], measurements=["x_dot"], performance={"x": 2.0}, control_weights={"F": 1e-3},
                disturbances={"x0": 1.0}, noise={"x_dot": 1e-4})
    args.update(kw)
    return generalized_plant(G, **args)


def test_structure_and_values():
    gp = _plant(input_disturbances={"F": 5.0})
    assert gp.w == ("w_x0", "w_F_in", "n_x_dot") and gp.u == ("F",)
    assert gp.z == ("z_x", "z_F") and gp.y == ("x_dot",)
    assert (gp.nmeas, gp.ncon) == (1, 1)
    assert list(gp.P.input_labels) == [*gp.w, *gp.u] and list(gp.P.output_labels) == [*gp.z, *gp.y]
    G, (m, c, k) = _mass_spring()
    w = 2 * np.pi * 3.0
    s = 1j * w
    T = (c * s + k) / (m * s * s + c * s + k)          # x / x0
    Cmp = 1 / (m * s * s + c * s + k)                  # x / F
    H = np.squeeze(control.frequency_response(gp.P, [w]).complex)
    assert H[0, 0] == pytest.approx(2.0 * T, rel=1e-9)            # z_x / w_x0 = W_p T W_d
    assert H[0, 1] == pytest.approx(2.0 * 5.0 * Cmp, rel=1e-9)    # force disturbance through the actuator
    assert H[0, 3] == pytest.approx(2.0 * Cmp, rel=1e-9)          # z_x / u
    assert H[1, 3] == pytest.approx(1e-3) and H[1, 0] == 0        # z_F = W_u u
    assert H[2, 2] == pytest.approx(1e-4)                          # y = x_dot + W_n n
    assert H[2, 0] == pytest.approx(s * T, rel=1e-9)


def test_weights_are_checked():
    s = control.tf("s")
    with pytest.raises(WeightError, match="improper"):
        _plant(performance={"x": s + 1})
    with pytest.raises(WeightError, match="not stable"):
        _plant(performance={"x": 1 / s})
    with pytest.raises(ValueError):
        _plant(noise={"x_dot": 1 / (s - 1)})


def test_rank_errors_say_what_to_add():
    with pytest.raises(RankError, match="control weight"):
        _plant(control_weights={})
    with pytest.raises(RankError, match=r"measurement noise .* \['x'\]"):
        _plant(noise={}, measurements=["x"])
    # x_dot needs no noise channel here: the floor velocity reaches it directly (D21 = c/m)
    assert _plant(noise={}).nmeas == 1
    s = control.tf("s")
    with pytest.raises(RankError, match="control weight"):  # strictly proper control weight: D12 = 0
        _plant(control_weights={"F": 1 / (s + 1)})


def test_name_errors_list_the_available_names():
    with pytest.raises(SignalNameError, match=r"available: \['x', 'x_dot'\]"):
        _plant(measurements=["x_ddot"])
    with pytest.raises(SignalNameError, match=r"available: \['F', 'x0'\]"):
        _plant(controls=["Fz"])
    with pytest.raises(SignalNameError, match="neither controls nor disturbances"):
        _plant(disturbances={})
    assert issubclass(SignalNameError, ValueError) and issubclass(RankError, ValueError)


def test_hinfsyn_on_the_plant_names_the_controller_like_the_rig():
    gp = _plant(performance={"x": makeweight(1e3, 2 * np.pi * 2, 0.1)})
    res = hinfsyn(gp.P, gp.nmeas, gp.ncon)
    assert list(res.K.input_labels) == ["x_dot"] and list(res.K.output_labels) == ["F"]
    assert np.isfinite(res.gamma)


def test_avis_plant_on_stage_on_avis(stage_kane):
    gp = avis_plant(stage_kane, payload=["x1", "z1", "theta"], measurements=["x1_dot", "z1_dot", "theta_dot"],
                    controls=["F_x", "F_z", "M"], performance_weight=0.5, effort_weight=1e-5,
                    floor_weight=1.0, force_weight={"F_x": 9e4, "F_z": 9e4, "M": 300.0, "F_a": 900.0},
                    noise_weight=0.1)
    assert gp.w[:4] == ("w_x0", "w_z0", "w_theta0", "w_F_a")  # the stage force is a disturbance
    assert gp.P.nstates == 8 and (gp.nmeas, gp.ncon) == (3, 3)
    with pytest.raises(SignalNameError, match="no weight for signal 'F_a'"):
        avis_plant(stage_kane, payload=["x1"], measurements=["x1_dot", "z1_dot", "theta_dot"],
                   controls=["F_x", "F_z", "M"], performance_weight=0.5, effort_weight=1e-5,
                   floor_weight=1.0, force_weight={"F_x": 1.0}, noise_weight=0.1)



