"""PNG figures of a design: files, overwrite rules, and the plotted data checked by other routes."""

import control
import numpy as np
import pytest

from avis_design import designs, rigs
from avis_design.closed_loop import pole_summary
from avis_design.controller import Controller, Signal
from avis_design.design_figures import design_curves, figure_paths, write_design_figures
from avis_design.designs import DesignResult
from avis_design.margins import disk_margins_loop_at_a_time, rig_loop_transfer

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def two_path():
    rig = rigs.load("two-path")
    return rig, designs.design(rig, "path-damping")


def test_writes_three_pngs_atomically_and_refuses_to_overwrite(two_path, tmp_path):
    import matplotlib.image as mpimg

    rig, res = two_path
    paths = write_design_figures(res, rig, tmp_path)
    assert list(paths) == ["frequency", "loops", "poles"]
    assert paths == figure_paths(res, tmp_path)
    for p in paths.values():
        assert p.name.startswith("two-path_path-damping_")
        assert p.read_bytes()[:8] == PNG
        h, w = mpimg.imread(p).shape[:2]
        assert h > 300 and w > 600
    assert sorted(x.name for x in tmp_path.iterdir()) == sorted(p.name for p in paths.values())  # no temp files
    with pytest.raises(FileExistsError, match="two-path_path-damping_frequency.png"):
        write_design_figures(res, rig, tmp_path)
    before = paths["poles"].stat().st_mtime_ns
    assert write_design_figures(res, rig, tmp_path, force=True) == paths
    assert paths["poles"].stat().st_mtime_ns >= before


def test_curves_match_the_hinf_module_peaks_and_the_exact_sensitivity_norm(stage_rig):
    """Transmissibility/compliance (velocity-input closed loop of frequency_curves) against
    stage_on_avis_hinf.peaks (displacement-input loop_response); max |S_i| on the grid against
    the exact H-infinity norm of S_ii (modulus margin, sigma = 1).  Velocity skyhook (zeta 0.7):
    with floor displacement input the acceleration outputs of the ready skyhook are improper."""
    from avis_design.closed_loop import close_loop
    from avis_design.controllers import skyhook
    from derivations.designs.stage_on_avis_hinf import peaks

    model = stage_rig.derive("kane")
    ctrl = skyhook(model, axes=("x1", "z1", "theta"), actuators=("F_x", "F_z", "M"), zeta=0.7, sensor="velocity")
    plant = model.to_statespace(outputs=ctrl.input_names, floor=None)
    sky = DesignResult(stage_rig.id, ctrl, pole_summary(plant), pole_summary(close_loop(plant, [ctrl])))
    f = np.logspace(np.log10(0.5), np.log10(500), 800)
    d = design_curves(sky, stage_rig, f)
    assert d["kind"] == "floor" and d["closable"]
    ref = peaks(model, sky.controller, f)
    num = model.numeric()
    for (fl, c), act in zip((("x0", "x1"), ("z0", "z1"), ("theta0", "theta")), ("F_x", "F_z", "M")):
        i = model.coordinates.index(c)
        assert np.max(d["closed"]["transmissibility"][(fl, c)]) == pytest.approx(ref[c]["transmissibility"], rel=1e-6)
        assert np.max(d["closed"]["compliance"][(act, c)]) * num.K[i, i] == pytest.approx(
            ref[c]["compliance_normalised"], rel=1e-6)
        assert np.max(d["open"]["transmissibility"][(fl, c)]) > 10 * np.max(d["closed"]["transmissibility"][(fl, c)])
    L = rig_loop_transfer(model, sky.controller)
    fd = np.logspace(0, 2.5, 3000)  # the skyhook loops peak in |S| between 5 and 100 Hz
    dense = design_curves(sky, stage_rig, fd)["loops"]
    for u, dm in zip(sky.controller.output_names, disk_margins_loop_at_a_time(L, sigma=1.0)):
        s_peak = np.max(np.abs(dense[u]["S"]))
        assert s_peak <= (1 / dm.alpha) * (1 + 1e-6) and s_peak >= 0.99 / dm.alpha
    assert set(d["poles"]) == {"open", "closed", "controller"}
    np.testing.assert_allclose(np.sort_complex(d["poles"]["closed"]), np.sort_complex(sky.closed_loop.poles))


def test_floorless_rig_draws_the_disturbance_response(two_path):
    """two-path (seed 003, fixed frame): w_1 -> coordinates, passive curve = (K - w^2 M)^-1 B."""
    rig, res = two_path
    model = rig.derive("kane")
    f = np.array([50.0, 160.0, 700.0])
    d = design_curves(res, rig, f)
    assert d["kind"] == "disturbance"
    num = model.numeric()
    for k, fk in enumerate(f):
        w = 2 * np.pi * fk
        q = np.linalg.solve(num.K - w * w * num.M, num.B[:, 0])
        for i, c in enumerate(model.coordinates):
            assert d["open"]["transmissibility"][("w_1", c)][k] == pytest.approx(abs(q[i]), rel=1e-8)
    assert set(d["loops"]) == {"f_3", "f_4"}


def test_feedforward_controller_gets_passive_curves_and_no_loop_figure(stage_rig, tmp_path):
    model = stage_rig.derive("kane")
    ff = Controller(control.ss([], [], [], [[2.0]]), "ff", stage_rig.id, (Signal("r_pos", "m"),), (Signal("F_a", "N"),))
    plant = model.to_statespace(floor=None)
    res = DesignResult(stage_rig.id, ff, pole_summary(plant), pole_summary(plant))
    d = design_curves(res, stage_rig, np.logspace(0, 2, 50))
    assert not d["closable"] and d["closed"] is None and d["loops"] == {}
    assert set(write_design_figures(res, stage_rig, tmp_path)) == {"frequency", "poles"}


def test_bad_input(stage_rig, two_path, tmp_path):
    rig, res = two_path
    with pytest.raises(ValueError, match="rig 'two-path'.*rig 'stage-on-avis'"):
        design_curves(res, stage_rig)
    file = tmp_path / "not_a_dir"
    file.write_text("x")
    with pytest.raises(NotADirectoryError, match="not_a_dir"):
        write_design_figures(res, rig, file)


def test_design_panels_are_drawn_and_validated(stage_rig, tmp_path):
    """A design's own curves (DesignResult.curves["design"]) become <rig>_<kind>_design.png."""
    from avis_design.design_figures import design_panels
    from matplotlib.image import imread

    model = stage_rig.derive("kane")
    ff = Controller(control.ss([], [], [], [[2.0]]), "ff", stage_rig.id, (Signal("r_pos", "m"),), (Signal("F_a", "N"),))
    plant = model.to_statespace(floor=None)
    f = np.logspace(0, 2, 40)
    spec = design_panels("two curves", [{"f_hz": f, "ylabel": "|H|", "series": {"a": 1 / f, "b": f}, "dashed": ["b"]}])
    res = DesignResult(stage_rig.id, ff, pole_summary(plant), pole_summary(plant), curves={"design": spec})
    paths = write_design_figures(res, stage_rig, tmp_path)
    assert set(paths) == {"frequency", "poles", "design"} and paths["design"] == figure_paths(res, tmp_path)["design"]
    img = imread(paths["design"])
    assert img.shape[1] > 400 and float(img[..., :3].std()) > 0.02
    with pytest.raises(ValueError, match="panel 0: series \\['b'\\] do not have the length"):
        design_panels("x", [{"f_hz": f, "series": {"a": f, "b": f[:-1]}}])
    with pytest.raises(ValueError, match="positive frequencies"):
        design_panels("x", [{"f_hz": -f, "series": {"a": f}}])
    with pytest.raises(ValueError, match="at least one panel"):
        design_panels("x", [])
