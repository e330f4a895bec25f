"""Which designs apply to a rig: :func:`avis_design.designs.applicability` asks the check each
generic design was registered with, the very refusals the design raises (one rule), so the
reason listed is the message the design itself gives."""

from pathlib import Path

import pytest

from avis_design import designs, rigs
from avis_design.designs import DesignNotApplicable

DATA = Path(__file__).parent / "data" / "stranger"
MICROSCOPE, ENGINE, GRANITE = DATA / "microscope.toml", DATA / "engine_mount.toml", DATA / "granite_table.toml"


@pytest.fixture(scope="module")
def microscope():
    return rigs.load(MICROSCOPE)


def _refusal(rig, kind, **options) -> str:
    with pytest.raises(DesignNotApplicable) as info:
        designs.design(rig, kind, **options)
    return str(info.value)


def test_accelerometer_rig_lists_skyhook_and_pid_as_not_applicable(microscope):
    """Six accelerometers, no velocity sensor: skyhook and pid refuse, with the reason the
    design gives; hinf and mu pass their checks."""
    reasons = {k: designs.applicability(microscope, k) for k in designs.available(microscope)}
    assert set(reasons) == {"hinf", "mu", "pid", "skyhook"}
    for kind in ("skyhook", "pid"):
        assert "declares no velocity sensor" in reasons[kind]
        assert reasons[kind] == _refusal(microscope, kind)
    assert reasons["hinf"] is None and reasons["mu"] is None


def test_fixed_floor_engine_mount_mu_needs_floor_inputs():
    rig = rigs.load(ENGINE)
    reason = designs.applicability(rig, "mu")
    assert "has no floor inputs" in reason
    assert reason == _refusal(rig, "mu")
    assert designs.applicability(rig, "hinf") is None


def test_options_enter_the_check():
    """The granite table has geophones only: pid applies, but not with a position loop."""
    rig = rigs.load(GRANITE)
    assert designs.applicability(rig, "pid") is None
    reason = designs.applicability(rig, "pid", position_fc_hz=5.0)
    assert "declares no position sensor" in reason
    assert reason == _refusal(rig, "pid", position_fc_hz=5.0)
    reason = designs.applicability(rig, "skyhook", collocation_min=1.0 + 0.0, sensors=("gx1",), actuators=("vz1",))
    assert "no actuator has a collocated velocity sensor" in reason
    assert reason == _refusal(rig, "skyhook", collocation_min=1.0, sensors=("gx1",), actuators=("vz1",))


def test_rig_file_designs_are_checked_with_the_file_options(tmp_path):
    """A rig-file design of a generic kind is asked with the options of its table."""
    text = MICROSCOPE.read_text()
    f = tmp_path / "microscope_designs.toml"
    f.write_text(text + '\n[designs.damper]\nkind = "skyhook"\n\n[designs.quiet]\nkind = "hinf"\n'
                 'options = { transmissibility_bound = 3.0 }\n')
    rig = rigs.load(f)
    assert "declares no velocity sensor" in designs.applicability(rig, "damper")
    assert designs.applicability(rig, "quiet") is None


def test_rig_specific_designs_always_apply():
    assert designs.applicability("tcn25", "hinf") is None  # registered for the rig
    reason = designs.applicability("two-path", "skyhook")  # generic, by rig id: the rig is loaded
    assert "declares no velocity sensor" in reason
    assert reason == designs.applicability(rigs.load("two-path"), "skyhook")


def test_unknown_design_is_refused_with_the_choices(microscope):
    with pytest.raises(ValueError, match="has no 'skyhok' design.*did you mean 'skyhook'"):
        designs.applicability(microscope, "skyhok")


def test_every_generic_kind_has_a_check():
    designs.available()  # loads the design modules
    assert set(designs.CHECKS) == set(designs.generic_kinds())
