"""Monte Carlo over a parameter box against mu's guarantees (avis_design.robust.montecarlo).

Case: tcn25 with its H-infinity controller, motor constant tau1 (N/V, nominal -10) in
[-120, -2]: one real scalar block.  The loop loses stability at tau1 = -82.479 (20.75 Hz),
i.e. at delta = -0.36405 of the half range (centre -61, half range 59), so most of the box is certified and the rest is
not: samples beyond 1/mu go unstable.  Cross-checks re-evaluate the rig model at the
sampled parameter values through the sweep's ClosedLoop quantity (an independent route:
model.with_values -> to_statespace -> close_loop)."""

import numpy as np
import pytest

from avis_design import designs, rigs, sweep
from avis_design.robust import montecarlo as mc
from avis_design.sweep import Distribution, SweepError

RANGES = {"tau1": (-120.0, -2.0)}
DELTA_CRIT = 0.36404945  # tau1 = -82.479 N/V, found below by bisection on the re-evaluated model


@pytest.fixture(scope="module")
def setup():
    rig = rigs.load("tcn25")
    model = rig.derive()
    ctrl = designs.design(rig, "hinf").controller
    loop = mc.parametric_loop(model, ctrl, RANGES)
    return rig, model, ctrl, loop


@pytest.fixture(scope="module")
def omega(setup):
    loop = setup[3]
    cross = [w for _, w in mc.crossing_frequencies(loop)]
    return np.unique(np.concatenate([[0.0], 2 * np.pi * np.logspace(-1, 2.5, 6), cross]))


@pytest.fixture(scope="module")
def result(setup, omega):
    rig, model, ctrl, loop = setup
    return mc.monte_carlo_mu(model, ctrl, RANGES, 150, loop=loop, omega=omega, mu_method="osborne", seed=3)


_DIRECT = {}


def _direct(rig, model, tau1):
    if "q" not in _DIRECT:  # design once
        _DIRECT["q"] = sweep.ClosedLoop("hinf", f_hz=np.logspace(-1, 2.5, 200), pairs=[("z0", "z")]).prepare(rig, model)
    q = _DIRECT["q"]
    return q.evaluate(model, {**model.values, "tau1": tau1}), q.f_hz


def test_lft_equals_reevaluated_model(setup):
    rig, model, ctrl, loop = setup
    assert loop.ranks == (1,)  # tau1 scales one column of B: rank one
    for d in (-1.0, -0.3, 0.0, 0.2, 0.5):
        out, f = _direct(rig, model, float(loop.to_values([d])[0, 0]))
        assert -loop.spectral_abscissa([d]) == pytest.approx(float(out["stability_margin"]), rel=1e-8, abs=1e-9)
        if d > -DELTA_CRIT:  # stable: the transmissibility peak on the same grid (leaky floor: ~1e-5)
            assert loop.gain([d], 2 * np.pi * f).max() == pytest.approx(float(out["peak_transmissibility"][0]), rel=2e-4)


def test_crossing_is_the_true_stability_boundary(setup):
    rig, model, ctrl, loop = setup
    (t, w), *_ = sorted(mc.crossing_frequencies(loop))
    assert t == pytest.approx(DELTA_CRIT, rel=1e-5)
    assert w / (2 * np.pi) == pytest.approx(20.747, rel=1e-3)
    tau = lambda d: float(loop.to_values([d])[0, 0])  # noqa: E731
    assert tau(-t) == pytest.approx(-82.479, rel=1e-4)  # more motor gain (tau1 < 0) destabilises
    assert _direct(rig, model, tau(-t * (1 - 1e-4)))[0]["stability_margin"] > 0
    assert _direct(rig, model, tau(-t * (1 + 1e-4)))[0]["stability_margin"] < 0


def test_samples_respect_the_mu_guarantee(result):
    f = result.figures
    assert result.consistent, str(result)
    # (a) the certificate: nothing certified is unstable, and it is real (0.15 < 1/mu <= true radius)
    assert f["n_unstable_inside_certified"] == 0 and f["n_inside_certified"] > 20
    assert 0.1 < f["certified_radius"] <= DELTA_CRIT * (1 + 1e-6)
    # the real lower bound finds the exact boundary, and its delta puts a pole on the axis at 20.75 Hz
    assert f["destabilising_radius"] == pytest.approx(DELTA_CRIT, rel=1e-5)
    assert f["critical_hz"] == pytest.approx(20.747, rel=1e-3)
    # perturbations beyond 1/mu_lower do go unstable: the bound is tight from the sampled side
    assert f["n_unstable"] > 30
    assert DELTA_CRIT <= f["sampled_unstable_min_radius"] < 1.1 * DELTA_CRIT
    assert np.all(result.stable[result.delta_norm < DELTA_CRIT])
    # (b) performance on the certified ball: sampled worst <= guarantee at every frequency
    assert f["max_per_frequency_ratio"] <= 1.0
    assert 0.99 < f["sampled_over_guarantee"] <= 1.0
    assert f["gain_at_worst_delta"] == pytest.approx(f["lower_bound_peak"], rel=1e-9)
    assert f["lower_bound_peak"] <= f["guaranteed_peak"]


def test_table_and_text(result):
    t = result.table
    assert {"certified_radius", "sampled_over_guarantee"} <= set(t["quantity"])
    assert "verdict: consistent" in str(result)


def test_uncovered_distributions(setup, omega, result):
    rig, model, ctrl, loop = setup
    mu = (result.rs, result.wcg, result.perf_radius)
    wide = [Distribution("tau1", "uniform", -130.0, -2.0, "N/V")]
    with pytest.raises(mc.CoverageError, match=r"'tau1'.*outside the uncertainty set \[-120, -2\]"):
        mc.monte_carlo_mu(model, ctrl, RANGES, 10, loop=loop, omega=omega, mu=mu, distributions=wide)
    with pytest.raises(mc.CoverageError, match="unbounded"):
        mc.monte_carlo_mu(model, ctrl, RANGES, 10, loop=loop, omega=omega, mu=mu,
                          distributions=[Distribution("tau1", "normal", -10.0, 5.0, "N/V")])
    with pytest.raises(mc.CoverageError, match="not in the uncertainty set"):
        mc.monte_carlo_mu(model, ctrl, RANGES, 10, loop=loop, omega=omega, mu=mu,
                          distributions=[Distribution("m", "uniform", 300.0, 400.0, "kg")])
    flagged = mc.monte_carlo_mu(model, ctrl, RANGES, 200, loop=loop, omega=omega, mu=mu, distributions=wide,
                                allow_uncovered=True, seed=1)
    out = ~flagged.covered
    assert out.sum() > 0 and np.all(flagged.values[out, 0] < -120.0)
    assert flagged.figures["n_not_covered"] == out.sum()


@pytest.mark.parametrize("ranges, pair, message", [
    ({}, None, "ranges is empty"),
    ({"tau9": (1.0, 2.0)}, None, "'tau9' is not one of"),
    ({"tau1": (-2.0, -120.0)}, None, "need hi > lo"),
    ({"tau1": (-12.0, -8.0)}, ("z0", "nope"), "pair"),
])
def test_bad_inputs(setup, ranges, pair, message):
    rig, model, ctrl, loop = setup
    with pytest.raises(ValueError, match=message):
        mc.parametric_loop(model, ctrl, ranges, pair=pair)


def test_sweep_quantity_robust_mc(setup):
    rig, model, ctrl, loop = setup
    res = sweep.run_sweep(rig, ["tau1=uniform:-120:-2"], "robust_mc", sample=24, seed=2, controller="hinf",
                          f_hz=[10.0], mu_method="osborne", scheduler="serial")
    lines, ok = sweep.robust_mc_report(res)
    assert ok, lines
    info = res.manifest["quantity_info"]
    assert info["destabilising_radius"] == pytest.approx(DELTA_CRIT, rel=1e-5)
    ds = res.dataset()
    tau = ds["tau1"].values
    d = (tau - (-61.0)) / 59.0
    assert np.allclose(ds["delta_norm"].values, np.abs(d))
    assert np.array_equal(ds["stable"].values == 1.0, d > -DELTA_CRIT)
    # stability margin of each point equals the independent re-evaluation
    for k in range(3):
        out, _ = _direct(rig, model, float(tau[k]))
        assert ds["stability_margin"].values[k] == pytest.approx(float(out["stability_margin"]), rel=1e-8)
    assert np.nanmax(ds["bound_ratio"].values) <= 1.0


def test_sweep_quantity_refuses_unbounded_sets(setup):
    rig = setup[0]
    with pytest.raises(SweepError, match="'tau1' is normal.*uniform:LO:HI"):
        sweep.run_sweep(rig, ["tau1=normal:-10:2"], "robust_mc", sample=4, controller="hinf", scheduler="serial")


@pytest.mark.slow
def test_cli_sweep_robust_mc(tmp_path):
    from click.testing import CliRunner

    from avis_design.cli import main

    out = tmp_path / "mc.parquet"
    r = CliRunner().invoke(main, ["sweep", "tcn25", "--param", "tau1=uniform:-120:-2", "--sample", "12",
                                  "--controller", "hinf", "--quantity", "robust_mc", "--f-hz", "10:30:20",
                                  "--scheduler", "serial", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "verdict: consistent" in r.output and "destabilising radius 1/mu_lower = 0.364" in r.output


@pytest.mark.slow
def test_two_motor_constants(setup):
    """Two real blocks (tau1, tau2): the certificate is conservative (LMI-free Osborne bound),
    the real lower bound finds the destabilising vertex direction, samples sit between."""
    rig, model, ctrl, _ = setup
    ranges = {"tau1": (-120.0, -2.0), "tau2": (-60.0, -2.0)}
    loop = mc.parametric_loop(model, ctrl, ranges)
    cross = [w for _, w in mc.crossing_frequencies(loop)]
    w = np.unique(np.concatenate([[0.0], 2 * np.pi * np.logspace(-1, 2.5, 6), cross]))
    res = mc.monte_carlo_mu(model, ctrl, ranges, 400, loop=loop, omega=w, mu_method="osborne")
    f = res.figures
    assert res.consistent, str(res)
    assert 0.25 < f["certified_radius"] <= f["destabilising_radius"] <= f["sampled_unstable_min_radius"]
    assert f["destabilising_radius"] == pytest.approx(min(t for t, _ in mc.crossing_frequencies(loop)), rel=1e-5)
    assert 0.9 < f["sampled_over_guarantee"] <= 1.0
