"""Controller order reduction with closed-loop re-check.

Independent references: python-control ``hankel_singular_values`` (slycot ab13ad) for
the Hankel singular values; the balanced-truncation error bound
``||K - K_r||_inf <= 2 sum(discarded sigma_i)`` (Enns 1984, Glover 1984); slycot
``ab13dd`` for the reduced closed-loop norm.
"""

import math

import control
import numpy as np
import pytest
import slycot

from avis_design.synthesis import SynthesisError, SynthesisInputError, hinfsyn, lft_lower
from avis_design.synthesis.examples import isolator_mixsyn
from avis_design.synthesis.reduction import hankel_singular_values, reduce_controller, reduce_feedback


@pytest.fixture(scope="module")
def design():
    _, P, nmeas, ncon = isolator_mixsyn()
    return P, hinfsyn(P, nmeas, ncon)


def ab13dd(sys):
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    return slycot.ab13dd("C", "I", "N", "D", n, B.shape[1], C.shape[0], A, np.eye(n), B, C, D)[0]


# python-control takes the square root of the Gramian product's eigenvalues as computed: the
# tiniest come out slightly negative (NaN, with a RuntimeWarning); they are masked below
@pytest.mark.filterwarnings("ignore:invalid value encountered in sqrt:RuntimeWarning")
def test_hankel_singular_values_match_python_control(design):
    _, r = design
    hsv, n_unst = hankel_singular_values(r.K)
    ref = control.hankel_singular_values(r.K)
    assert n_unst == 0 and hsv.shape == ref.shape
    big = ref > 1e-5 * ref[0]                                 # tiny ones are at the Gramian accuracy limit
    assert np.allclose(hsv[big], ref[big], rtol=1e-5)


@pytest.mark.parametrize("method", ["truncate", "matchdc"])
@pytest.mark.parametrize("order", [6, 5])
def test_reduction_rechecks_the_loop(design, method, order):
    P, r = design
    red = reduce_controller(P, r.K, order, nmeas=1, ncon=1, method=method)
    assert red.order == order == red.K.nstates and red.order_full == r.K.nstates
    assert red.stable and red.gamma_full == pytest.approx(r.gamma, rel=1e-6)  # hinf_norm (1e-6) vs ab13dd
    # the reported closed-loop norm, recomputed by SLICOT
    assert red.gamma == pytest.approx(ab13dd(lft_lower(P, red.K, 1, 1)), rel=1e-5)
    assert red.change == pytest.approx(red.gamma / red.gamma_full - 1, rel=1e-12)
    # a-priori error bound (slack: the discarded sigma_i are known to ~1e-7 of sigma_1)
    assert red.controller_error <= red.error_bound * (1 + 1e-6) + 1e-7 * red.hsv[0]
    assert red.controller_error >= red.hsv[order] * (1 - 1e-3)   # no order-r model does better than sigma_r+1
    assert "stable" in red.summary() and f"{red.order_full} to {order}" in red.summary()
    assert list(red.K.input_labels) == list(r.K.input_labels)


def test_too_low_order_is_refused_or_reported(design):
    P, r = design
    with pytest.raises(SynthesisError, match="does not stabilise P"):
        reduce_controller(P, r.K, 2, nmeas=1, ncon=1)
    red = reduce_controller(P, r.K, 2, nmeas=1, ncon=1, require_stable=False)
    assert not red.stable and red.gamma == math.inf
    full = reduce_controller(P, r.K, 50, nmeas=1, ncon=1)
    assert full.K is r.K and full.change == 0.0 and full.controller_error == 0.0


def test_unstable_controller_keeps_its_unstable_poles():
    # G = 10/(s + 1) with the unstable controller k (s + 2)/((s - 0.5)(s + 3)) (negative
    # feedback; closed loop s^3 + 3.5 s^2 + 11 s + 18.5, Routh-stable) times two nearly
    # cancelling fast lead/lag pairs, which give two tiny Hankel singular values
    from avis_design.synthesis.ncf import four_block_plant

    s = control.tf("s")
    G = 10 / (s + 1)
    K = (s + 2) / ((s - 0.5) * (s + 3)) * (s + 40) * (s + 45) / ((s + 40.5) * (s + 45.5))
    Kpos = control.ss(-K)                                  # the LFT's u = K y is positive feedback
    P = four_block_plant(control.ss(G))
    hsv, n_unst = hankel_singular_values(Kpos)
    assert n_unst == 1 and hsv.shape == (3,)
    red = reduce_controller(P, Kpos, 2, nmeas=1, ncon=1)
    assert red.n_unstable == 1 and red.stable and red.order == 2
    poles = np.linalg.eigvals(red.K.A)
    assert np.min(np.abs(poles - 0.5)) < 1e-8                # the unstable pole is kept exactly
    assert abs(red.change) < 0.05
    assert red.controller_error <= red.error_bound * (1 + 1e-6) + 1e-9
    with pytest.raises(SynthesisError, match="full-order controller does not stabilise"):
        reduce_controller(P, control.ss(K), 2, nmeas=1, ncon=1)   # wrong sign: unstable loop


def test_reduce_feedback_negative_loop_matches_the_lft_form():
    s = control.tf("s")
    G = control.ss(10 / (s + 1))
    K = control.ss((s + 2) / ((s - 0.5) * (s + 3)) * (s + 40) * (s + 45) / ((s + 40.5) * (s + 45.5)))
    red = reduce_feedback(G, K, 2, sign=-1)                  # u = -K y
    from avis_design.synthesis.ncf import four_block_plant

    ref = reduce_controller(four_block_plant(G), control.ss(-K), 2, nmeas=1, ncon=1)
    assert red.gamma == pytest.approx(ref.gamma, rel=1e-9) and red.order == 2
    # independent check with python-control's negative-feedback connection
    loop = control.feedback(G, red.K, sign=-1)
    assert np.max(np.linalg.eigvals(control.ss(loop).A).real) < 0
    assert abs(red.change) < 0.05                              # margin b(G, K) = 1/gamma nearly kept
    with pytest.raises(SynthesisInputError, match="sign"):
        reduce_feedback(G, K, 2, sign=2)
    with pytest.raises(SynthesisInputError, match="K"):
        reduce_feedback(G, np.ones((2, 1)), 2)


def test_bad_input(design):
    P, r = design
    with pytest.raises(SynthesisInputError, match="order"):
        reduce_controller(P, r.K, 0, nmeas=1, ncon=1)
    with pytest.raises(SynthesisInputError, match="order"):
        reduce_controller(P, r.K, 2.0, nmeas=1, ncon=1)
    with pytest.raises(SynthesisInputError, match="method"):
        reduce_controller(P, r.K, 4, nmeas=1, ncon=1, method="hankel")
    with pytest.raises(SynthesisInputError, match="K"):
        reduce_controller(P, np.ones((2, 2)), 4, nmeas=1, ncon=1)
    with pytest.raises(SynthesisInputError, match="nmeas"):
        reduce_controller(P, r.K, 4)
    with pytest.raises(SynthesisInputError, match="K"):
        reduce_controller(P, control.c2d(r.K, 0.001), 4, nmeas=1, ncon=1)


def test_reduce_wired_controller_keeps_the_named_loop_stable():
    from avis_design.closed_loop import close_loop
    from avis_design.controller import Controller, Signal
    from avis_design.synthesis.reduction import reduce_wired_controller

    # two masses (100 kg, 10 kg), actuator force F on the first; the floor input w moves the
    # lower spring; sensors: velocities v1, v2
    m1, m2, k1, k2, c1, c2 = 100.0, 10.0, 4e3, 1.5e4, 20.0, 5.0
    A = np.array([[0, 1, 0, 0], [-(k1 + k2) / m1, -(c1 + c2) / m1, k2 / m1, c2 / m1],
                  [0, 0, 0, 1], [k2 / m2, c2 / m2, -k2 / m2, -c2 / m2]])
    B = np.array([[0, 0], [1 / m1, k1 / m1], [0, 0], [0, 0]])
    C = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    plant = control.ss(A, B, C, np.zeros((2, 2)), inputs=["F", "w"], outputs=["v1", "v2"])
    s = control.tf("s")
    # collocated velocity feedback F = K (-v1), with two nearly cancelling lead/lag pairs
    K = control.ss(300 * (s + 40) * (s + 45) / ((s + 40.5) * (s + 45.5)) / (1e-3 * s + 1))
    ctrl = Controller(control.ss(K.A, K.B, K.C, K.D, inputs=["e_v1"], outputs=["F"]), "test", "none",
                      (Signal("e_v1", "m/s"),), (Signal("F", "N"),), {"gain": 300.0})
    red_ctrl, res = reduce_wired_controller(plant, ctrl, 1)
    assert red_ctrl.sys.nstates == 1 and res.order_full == 3 and res.stable
    assert red_ctrl.input_names == ["e_v1"] and red_ctrl.output_names == ["F"]
    assert red_ctrl.figures["reduced_from_states"] == 3 and red_ctrl.figures["gain"] == 300.0
    assert abs(res.change) < 0.05
    # independent: the project's named interconnection closes the loop with the reduced controller
    cl = close_loop(plant, [red_ctrl])
    assert np.max(np.linalg.eigvals(np.asarray(cl.A)).real) < 0
    # the reduced controller approximates the full one (DC gain kept within the error bound)
    dc = lambda sys: float(np.real(np.squeeze(sys(1e-9j))))
    assert abs(dc(red_ctrl.sys) - dc(K)) <= res.error_bound * (1 + 1e-6) + 1e-9
    with pytest.raises(ValueError, match="not a plant input"):
        reduce_wired_controller(plant, Controller(control.ss([], [], [], [[1.0]], inputs=["v1"], outputs=["Fz"]),
                                                  "t", "none", (Signal("v1", "m/s"),), (Signal("Fz", "N"),)), 1)
