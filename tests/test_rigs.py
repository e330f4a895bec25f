"""Rig files: loading, unit conversion, and every documented error."""

from pathlib import Path

import pytest

from avis_design import rigs
from avis_design.rigs import RigError

GOOD = rigs.builtin_path("stage-on-avis").read_text()


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "my_rig.toml"
    path.write_text(text)
    return path


def test_names_lists_builtin_rigs():
    assert "stage-on-avis" in rigs.names()


def test_units_are_converted_to_si(stage_rig):
    p = stage_rig.parameters
    assert p["m_a"].value == pytest.approx(0.15)  # 150 g
    assert p["k_x"].value == pytest.approx(91_000.0)  # 91 N/mm
    assert p["h_a"].value == pytest.approx(0.03)  # 30 mm
    assert p["h_c"].value == pytest.approx(-0.02)
    assert p["m_1"].source.startswith("seed 000")


def test_every_parameter_has_a_source(stage_rig):
    for p in stage_rig.parameters.values():
        assert p.source.startswith(("seed", "assumed:", "standard"))


def test_load_by_path_equals_load_by_name(tmp_path, stage_rig):
    rig = rigs.load(write(tmp_path, GOOD))
    assert rig.values == stage_rig.values


def test_unknown_rig_name_suggests():
    with pytest.raises(RigError, match="unknown rig 'stage-on-avsi'.*did you mean 'stage-on-avis'"):
        rigs.load("stage-on-avsi")


def test_missing_field_names_file_and_field(tmp_path):
    text = "\n".join(line for line in GOOD.splitlines() if not line.startswith("k_z "))
    path = write(tmp_path, text)
    with pytest.raises(RigError, match=r"my_rig\.toml: missing field 'parameters\.k_z'"):
        rigs.load(path)


def test_typo_in_field_name_is_named(tmp_path):
    path = write(tmp_path, GOOD.replace("k_theta =", "k_tehta ="))
    with pytest.raises(RigError, match=r"my_rig\.toml: unknown parameter 'parameters\.k_tehta'.*did you mean 'k_theta'"):
        rigs.load(path)


def test_wrong_unit_dimension(tmp_path):
    path = write(tmp_path, GOOD.replace('unit = "N/mm"', 'unit = "kg"', 1))
    with pytest.raises(RigError, match=r"my_rig\.toml: field 'parameters\.k_x\.unit'.*expected a unit convertible to 'N/m'"):
        rigs.load(path)


def test_unparseable_unit(tmp_path):
    path = write(tmp_path, GOOD.replace('unit = "g"', 'unit = "grm"', 1))
    with pytest.raises(RigError, match=r"parameters\.m_a\.unit.*cannot parse unit 'grm'"):
        rigs.load(path)


@pytest.mark.parametrize("field,old,new", [
    ("m_1", "value = 4.0", "value = -4.0"),
    ("m_1", "value = 4.0", "value = 0.0"),
    ("I", "value = 0.0138", "value = -0.0138"),
    ("k_a", "value = 148.0", "value = -1.0"),
])
def test_non_physical_values_refused(tmp_path, field, old, new):
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(RigError, match=rf"field 'parameters\.{field}' must be positive"):
        rigs.load(path)


def test_negative_damping_refused_zero_allowed(tmp_path):
    with pytest.raises(RigError, match=r"parameters\.d_a' must be >= 0"):
        rigs.load(write(tmp_path, GOOD.replace("value = 0.094", "value = -0.094")))
    assert rigs.load(write(tmp_path, GOOD.replace("value = 0.094", "value = 0.0"))).values["d_a"] == 0.0


def test_missing_source_refused(tmp_path):
    path = write(tmp_path, GOOD.replace('source = "standard gravity"', 'source = "folklore"'))
    with pytest.raises(RigError, match=r"parameters\.g\.source' must start with"):
        rigs.load(path)


def test_not_toml(tmp_path):
    with pytest.raises(RigError, match=r"my_rig\.toml: not valid TOML"):
        rigs.load(write(tmp_path, "[rig\nid = "))


def test_value_of_wrong_type(tmp_path):
    path = write(tmp_path, GOOD.replace("value = 4.0", 'value = "four"', 1))
    with pytest.raises(RigError, match=r"field 'parameters\.m_1\.value' must be a float"):
        rigs.load(path)


def test_missing_file():
    with pytest.raises(RigError, match="no such rig file"):
        rigs.load("/nonexistent/rig.toml")


def test_unknown_derivation_method(stage_rig):
    with pytest.raises(ValueError, match="unknown derivation method 'hamilton'"):
        stage_rig.derive("hamilton")


# -- Monte Carlo spreads in the rig file ------------------------------------------------------------
SPREAD = ', spread = "uniform:80:100", spread_source = "assumed: +-10 % rubber stiffness" }'


def _with_spread(text: str, param: str, tail: str) -> str:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"{param} ="):
            assert line.endswith(" }")
            lines[i] = line[:-2] + tail
    return "\n".join(lines) + "\n"


def test_spread_is_read_in_the_files_unit(tmp_path):
    k_x = next(line for line in GOOD.splitlines() if line.startswith("k_x ="))
    assert 'unit = "N/mm"' in k_x  # the spread below is in N/mm
    rig = rigs.load(write(tmp_path, _with_spread(GOOD, "k_x", SPREAD)))
    p = rig.parameters["k_x"]
    assert p.spread == "uniform:80:100 N/mm" and p.spread_source.startswith("assumed:")
    assert rig.parameters["m_1"].spread == ""
    from avis_design import sweep

    d = sweep.parse_param("k_x", rig)
    assert (d.kind, d.a, d.b) == ("uniform", pytest.approx(80e3), pytest.approx(100e3))
    assert sweep.rig_spreads(rig) == ["k_x"]


@pytest.mark.parametrize("tail,needle", [
    (', spread = "uniform:100:80", spread_source = "assumed: x" }', r"parameters\.k_x\.spread': uniform:LO:HI needs HI > LO"),
    (', spread = "gauss:1:2", spread_source = "assumed: x" }', r"parameters\.k_x\.spread' must be 'uniform:LO:HI'"),
    (', spread = "uniform:a:b", spread_source = "assumed: x" }', r"must be numbers"),
    (', spread = "uniform:-5:100", spread_source = "assumed: x" }', r"parameters\.k_x\.spread LO' must be positive"),
    (', spread = "normal:90:0", spread_source = "assumed: x" }', r"normal:MEAN:STD needs STD > 0"),
    (', spread = "uniform:80:100" }', r"missing field 'parameters\.k_x\.spread_source'"),
    (', spread = "uniform:80:100", spread_source = "trust me" }', r"spread_source' must say where"),
    (', spread_source = "assumed: x" }', r"spread_source' given without"),
    (', spred = "uniform:80:100" }', r"unknown key 'parameters\.k_x\.spred'"),
])
def test_bad_spread_names_file_and_field(tmp_path, tail, needle):
    with pytest.raises(RigError, match=r"my_rig\.toml: .*" + needle):
        rigs.load(write(tmp_path, _with_spread(GOOD, "k_x", tail)))


def test_documented_example_parses_as_described():
    """docs/rig_file.md: its example's [rig] table and parameter entries load as documented."""
    import re
    import tomllib

    doc = (Path(__file__).resolve().parents[1] / "docs" / "rig_file.md").read_text()
    example = tomllib.loads(re.search(r"```toml\n(.*?)```", doc, re.S).group(1))
    assert example["rig"]["derivation"] == "derivations.stage_on_avis"
    # the documented entries, put into the real rig file, load with the documented meaning
    text = GOOD
    for name, entry in example["parameters"].items():
        line = next(line for line in GOOD.splitlines() if line.startswith(f"{name} ="))
        fields = ", ".join(f'{k} = {v!r}'.replace("'", '"') for k, v in entry.items())
        text = text.replace(line, f"{name} = {{ {fields} }}")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        rig = rigs.load(write(Path(tmp), text))
    assert rig.parameters["k_x"].value == pytest.approx(91e3) and rig.parameters["k_x"].spread == "uniform:82:100 N/mm"
    assert rig.parameters["m_1"].value == 4.0
