"""The avis-design CLI: return codes, messages and files written."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from avis_design.cli import main


@pytest.fixture()
def run():
    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(main, list(args), catch_exceptions=False)

    return invoke


def test_rigs(run):
    res = run("rigs")
    assert res.exit_code == 0
    assert "stage-on-avis" in res.output


@pytest.mark.parametrize("fmt,needle", [("text", "m_1 + m_a"), ("latex", "\\mathbf{K}"), ("json", '"method": "newton"')])
def test_derive_formats(run, fmt, needle):
    res = run("derive", "stage-on-avis", "--method", "newton" if fmt == "json" else "kane", "--format", fmt)
    assert res.exit_code == 0, res.output
    assert needle in res.output


def test_derive_json_is_valid(run):
    res = run("derive", "stage-on-avis", "--format", "json")
    start = res.output.index("{")
    data = json.loads(res.output[start:])
    assert data["matrices"]["D"][1][1] == "d_z"


def test_unknown_rig_is_exit_2_without_traceback(run):
    res = run("derive", "no-such-rig")
    assert res.exit_code == 2
    assert "unknown rig 'no-such-rig'" in res.output
    assert "Traceback" not in res.output


def test_bad_rig_file_names_field(run, tmp_path):
    from avis_design import rigs

    bad = tmp_path / "bad.toml"
    bad.write_text(rigs.builtin_path("stage-on-avis").read_text().replace("value = 4.0", "value = -4.0", 1))
    res = run("check", str(bad))
    assert res.exit_code == 2
    assert "bad.toml" in res.output and "parameters.m_1" in res.output


def test_check(run):
    res = run("check", "stage-on-avis")
    assert res.exit_code == 0, res.output
    assert "Controllability" in res.output and "Observability" in res.output


@pytest.mark.parametrize("kind", ["skyhook", "pid"])
def test_design_writes_files_and_refuses_overwrite(run, tmp_path, kind):
    from avis_design import runtime

    out = tmp_path / "out"
    res = run("design", "stage-on-avis", "--controller", kind, "--fs", "5000", "-o", str(out))
    assert res.exit_code == 0, res.output
    path = out / f"stage-on-avis_{kind}.json"
    assert path.exists() and (out / f"stage-on-avis_{kind}_report.txt").exists()
    for fig in ("frequency", "loops", "poles"):  # the design figures next to the report
        png = out / f"stage-on-avis_{kind}_{fig}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    loaded = runtime.load(path)
    assert loaded.dt == pytest.approx(1 / 5000)
    again = run("design", "stage-on-avis", "--controller", kind, "--fs", "5000", "-o", str(out))
    assert again.exit_code == 2 and "--force" in again.output
    forced = run("design", "stage-on-avis", "--controller", kind, "--fs", "5000", "-o", str(out), "--force")
    assert forced.exit_code == 0


def test_design_unknown_controller(run, tmp_path):
    res = run("design", "stage-on-avis", "--controller", "lqg", "-o", str(tmp_path))
    assert res.exit_code == 2
    assert "no 'lqg' design" in res.output


def test_demo_writes_everything_and_respects_force(run, tmp_path):
    out = tmp_path / "demo"
    res = run("demo", "stage-on-avis", "-o", str(out))
    assert res.exit_code == 0, res.output
    names = {p.name for p in out.iterdir()}
    for expected in ("stage-on-avis_model.json", "stage-on-avis_check.txt", "stage-on-avis_skyhook.json",
                     "stage-on-avis_pid.json", "stage-on-avis_cancellation.txt", "stage-on-avis_frequency.png"):
        assert expected in names
    assert "Kane == Lagrange" in res.output
    again = run("demo", "stage-on-avis", "-o", str(out))
    assert again.exit_code == 2 and "--force" in again.output


def test_sweep_command_runs_and_resumes(run, tmp_path):
    out = tmp_path / "modes.csv"
    args = ("sweep", "stage-on-avis", "--param", "k_x=80:100:3 N/mm", "--quantity", "modes", "--scheduler", "serial",
            "-o", str(out))
    first = run(*args)
    assert first.exit_code == 0, first.output
    assert out.exists() and "3 computed now" in first.output
    again = run(*args)
    assert again.exit_code == 0 and "0 computed now, 3 from earlier runs" in again.output


def test_sweep_command_bad_parameter_is_exit_2(run, tmp_path):
    res = run("sweep", "stage-on-avis", "--param", "k_q=1:2:3", "--quantity", "modes", "--scheduler", "serial",
              "-o", str(tmp_path / "x.csv"))
    assert res.exit_code == 2 and "k_q" in res.output


def test_report_command_writes_html(run, tmp_path):
    res = run("report", "stage-on-avis", "--controller", "skyhook", "-o", str(tmp_path / "rep"))
    assert res.exit_code == 0, res.output
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "<img" in html and "stage-on-avis" in html


def test_design_refused_when_the_sampled_data_loop_is_unstable(run, tmp_path):
    res = run("design", "two-path", "--controller", "path-damping", "--fs", "10000", "-o", str(tmp_path / "o"))
    assert res.exit_code == 1 and "sampled-data" in res.output and "UNSTABLE" in res.output
    assert not (tmp_path / "o" / "two-path_path-damping.json").exists()
    ok = run("design", "two-path", "--controller", "path-damping", "--fs", "20000", "-o", str(tmp_path / "o"))
    assert ok.exit_code == 0, ok.output


def test_designs_lists_kinds_and_options(run):
    res = run("designs", "stage-on-avis")
    assert res.exit_code == 0, res.output
    assert "skyhook" in res.output and "zeta=1.0" in res.output and "fs_hz=5000.0" in res.output
    assert "cubic-hexapod" not in res.output
    everything = run("designs")
    assert "cubic-hexapod" in everything.output and "tcn25" in everything.output


def test_design_option_reaches_the_design(run, tmp_path):
    from avis_design import runtime

    res = run("design", "stage-on-avis", "--controller", "skyhook", "-O", "zeta=0.5", "-o", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "zeta" in res.output and "0.5" in res.output
    # no --fs: a continuous design without a rate of its own is exported at 10 kHz
    assert runtime.load(tmp_path / "stage-on-avis_skyhook.json").fs_hz == pytest.approx(10_000.0)


@pytest.mark.parametrize("option,needle", [("zeta_typo=0.5", "no option 'zeta_typo'"), ("zeta", "expected NAME=VALUE")])
def test_design_bad_option_is_refused(run, tmp_path, option, needle):
    res = run("design", "stage-on-avis", "--controller", "skyhook", "-O", option, "-o", str(tmp_path))
    assert res.exit_code == 2 and needle in res.output
    assert not any(tmp_path.iterdir())


def test_design_sample_rate_resolution():
    from avis_design import designs

    assert designs.sample_rate_hz("stage-on-avis", "feaf") == 5000.0  # its fs_hz default
    assert designs.sample_rate_hz("stage-on-avis", "feaf", {"fs_hz": 2000}) == 2000.0
    assert designs.sample_rate_hz("stage-on-avis", "skyhook") is None
    assert designs.parse_options("stage-on-avis", "skyhook", ["zeta=0.4", "sensor=velocity"]) == {
        "zeta": 0.4, "sensor": "velocity"}
    with pytest.raises(ValueError, match="has no 'lqr' design"):
        designs.sample_rate_hz("stage-on-avis", "lqr")


def test_sweep_monte_carlo_from_the_rig_files_spreads(run, tmp_path):
    out = tmp_path / "mc.csv"
    res = run("sweep", "tcn25", "--sample", "3", "--quantity", "modes", "--scheduler", "serial", "-o", str(out))
    assert res.exit_code == 0, res.output
    assert "tau8" in out.read_text().splitlines()[0]
    bare = run("sweep", "tcn25", "--quantity", "modes", "--scheduler", "serial", "-o", str(tmp_path / "x.csv"))
    assert bare.exit_code == 2 and "--sample N" in bare.output


# --------------------------------------------------------------------------------------
# rig files wherever a rig id is taken; rig-file designs; plug-ins; exit codes
# --------------------------------------------------------------------------------------

QUIET = '\n[designs.quiet]\nkind = "pid"\noptions = { zeta = 0.4 }\n'


def _rig_copy(folder, extra: str = "", rig_id: str = "my-table", name: str = "my_table.toml"):
    """The built-in tcn25 rig file under another id (so no design is registered for it), plus EXTRA."""
    from avis_design import rigs

    text = rigs.builtin_path("tcn25").read_text(encoding="utf-8")
    assert text.count('id = "tcn25"') == 1
    path = folder / name
    path.write_text(text.replace('id = "tcn25"', f'id = "{rig_id}"') + extra, encoding="utf-8")
    return path


_DRIVER = """
import json, sys
from avis_design.cli import main
codes = []
for args in json.loads(sys.argv[1]):
    print("$ avis-design " + " ".join(args), flush=True)
    code = main.main(args=args, prog_name="avis-design", standalone_mode=False)
    codes.append(code or 0)
print("EXIT CODES " + json.dumps(codes), flush=True)
"""


def test_every_command_takes_a_rig_file_from_an_unrelated_directory(tmp_path):
    """A copied rig file under a new id, relative paths, cwd = a fresh directory, no PYTHONPATH:
    one process runs the commands in turn (one import), each exactly as the CLI parses it."""
    import os
    import subprocess
    import sys

    _rig_copy(tmp_path, QUIET)
    (tmp_path / "driver.py").write_text(_DRIVER, encoding="utf-8")
    rig = "my_table.toml"
    commands = [["check", rig], ["derive", rig, "--format", "json"], ["designs", rig],
                ["design", rig, "--controller", "quiet", "-o", "out"],
                ["export", rig, "--controller", "quiet", "--formats", "json", "-o", "exp"],
                ["verify", "exp/my-table_quiet.json"],
                ["report", rig, "--controller", "quiet", "-o", "rep"],
                ["sweep", rig, "--param", "k13=19:23:2 N/mm", "--quantity", "modes", "--scheduler", "serial",
                 "-o", "modes.csv"]]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    proc = subprocess.run([sys.executable, "driver.py", json.dumps(commands)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    codes = json.loads(proc.stdout.split("EXIT CODES ", 1)[1])
    assert codes == [0] * len(commands), log
    assert "unknown rig" not in log
    assert "my-table: inputs" in proc.stdout  # check
    assert json.loads((tmp_path / "out" / "my-table_quiet.json").read_text())["metadata"]["figures"][
        "rig_file_design"] == {"kind": "pid", "options": {"zeta": 0.4}}
    assert (tmp_path / "out" / "my-table_quiet_frequency.png").exists()
    assert "result: PASS" in proc.stdout  # verify of the exported file
    assert "my-table" in (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    import csv

    rows = list(csv.DictReader((tmp_path / "modes.csv").open(encoding="utf-8")))
    assert {float(r["k13"]) for r in rows} == {19_000.0, 23_000.0} and not any(r["error"] for r in rows)


def test_rig_file_designs_survive_the_warm_rig_cache(tmp_path, monkeypatch):
    from avis_design import designs, rigs

    path = _rig_copy(tmp_path, QUIET)
    cold = rigs.load(path)
    monkeypatch.setattr(rigs, "parse", lambda *a, **k: pytest.fail("the second load must come from the cache"))
    warm = rigs.load(path)
    assert warm.meta["designs"] == cold.meta["designs"]
    for rig in (cold, warm):
        kinds = designs.available(rig)
        assert "quiet" in kinds and set(designs.generic_kinds()) <= set(kinds)
        assert designs.design_source(rig, "quiet") == "rig file"
        assert designs.design_options(rig, "quiet")["zeta"] == 0.4  # the file's value is the default
        assert designs.parse_options(rig, "quiet", ["zeta=0.5"]) == {"zeta": 0.5}
        assert designs.summary(rig, "quiet").startswith("[rig file] pid with zeta=0.4")
    # an id has no file: the table is the file's, not the rig id's
    assert "quiet" not in designs.available("my-table")


def test_rig_file_design_builds_the_generic_kind_with_the_files_options(tmp_path):
    from avis_design import designs, rigs

    rig = rigs.load(_rig_copy(tmp_path, QUIET))
    result = designs.design(rig, "quiet", zeta=0.45)  # a call's option overrides the file's
    assert result.controller.kind == "quiet" and result.rig == "my-table"
    assert result.figures["zeta_design"] == 0.45
    assert result.figures["rig_file_design"] == {"kind": "pid", "options": {"zeta": 0.45}}
    assert result.closed_loop.stable


@pytest.mark.parametrize("extra,field,needle", [
    ('[designs.quiet]\nkynd = "pid"\n', "designs.quiet.kynd", "expected kind"),
    ('[designs.quiet]\noptions = { zeta = 0.4 }\n', "designs.quiet.kind", "missing field"),
    ('[designs.quiet]\nkind = "pdi"\n', "designs.quiet.kind", "did you mean 'pid'"),
    ('[designs.quiet]\nkind = 3\n', "designs.quiet.kind", "must be a string"),
    ('[designs.quiet]\nkind = "pid"\noptions = { zeda = 0.4 }\n', "designs.quiet.options.zeda", "did you mean 'zeta'"),
    ('[designs.quiet]\nkind = "pid"\noptions = { zeta = "high" }\n', "designs.quiet.options.zeta", "expected a number"),
    ('[designs.quiet]\nkind = "pid"\noptions = { zeta = { a = 1 } }\n', "designs.quiet.options.zeta", "a number, a string"),
    ('[designs.quiet]\nkind = "pid"\noptions = { sensors = ["sy1", { a = 1 }] }\n', "designs.quiet.options.sensors[1]",
     "a number, a string"),
    ('[designs.quiet]\nkind = "pid"\noptions = "zeta=0.4"\n', "designs.quiet.options", "table of option values"),
    ('[designs]\nquiet = 3\n', "designs.quiet", "must be a table"),
    ('[designs."2fast"]\nkind = "pid"\n', "designs.2fast", "starts with a letter"),
])
def test_rig_file_design_bad_field_names_the_file_and_the_field(run, tmp_path, extra, field, needle):
    from avis_design import designs, rigs

    path = _rig_copy(tmp_path, "\n" + extra)
    rig = rigs.load(path)  # the loader keeps the table; the designs module validates it on lookup
    with pytest.raises(rigs.RigError) as info:
        designs.available(rig)
    assert str(path) in str(info.value) and f"'{field}'" in str(info.value) and needle in str(info.value)
    res = run("designs", str(path))
    assert res.exit_code == 2 and str(path) in res.output and field in res.output and "Traceback" not in res.output


def test_rig_file_design_may_not_shadow_the_rigs_own_design(tmp_path):
    from avis_design import designs, rigs

    path = _rig_copy(tmp_path, '\n[designs.pid]\nkind = "hinf"\n', rig_id="tcn25")  # tcn25 has its own pid
    with pytest.raises(rigs.RigError, match=r"designs\.pid'.*already has a design 'pid'"):
        designs.design_function(rigs.load(path), "hinf")


@pytest.fixture()
def registry(monkeypatch):
    """The design registries and the plug-in bookkeeping, restored after the test."""
    import sys

    from avis_design import designs

    designs.available()  # the package's own designs are in before the snapshot
    saved = {k: dict(v) for k, v in designs.REGISTRY.items()}, dict(designs.GENERIC)
    monkeypatch.setattr(designs, "_plugins_loaded", set(designs._plugins_loaded))
    monkeypatch.setattr(designs, "_plugins_scanned", designs._plugins_scanned)
    modules = set(sys.modules)
    yield designs
    designs.REGISTRY.clear()
    designs.REGISTRY.update(saved[0])
    designs.GENERIC.clear()
    designs.GENERIC.update(saved[1])
    for name in set(sys.modules) - modules:
        if name.startswith("avis_cli_plugin"):
            del sys.modules[name]


def _fake_entry_points(monkeypatch, *specs):
    import importlib.metadata as md

    from avis_design import designs

    eps = md.EntryPoints(md.EntryPoint(name, value, designs.ENTRY_POINT_GROUP) for name, value in specs)
    real = md.entry_points

    def entry_points(**params):
        return eps if params.get("group") == designs.ENTRY_POINT_GROUP else real(**params)

    monkeypatch.setattr(md, "entry_points", entry_points)


def test_entry_points_register_designs(run, registry, tmp_path, monkeypatch):
    (tmp_path / "avis_cli_plugin_mod.py").write_text(
        "from avis_design.designs import register\n"
        "from derivations.designs.tcn25 import tcn25_pid\n"
        "register('my-table', 'plugin-pid')(tcn25_pid)\n", encoding="utf-8")
    (tmp_path / "avis_cli_plugin_fn.py").write_text(
        "from avis_design.designs import register_generic\n"
        "def plugin_generic(rig, *, gain: float = 1.0):\n"
        "    '''A plug-in's generic design.'''\n"
        "def setup():\n"
        "    register_generic('plugin-generic')(plugin_generic)\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    _fake_entry_points(monkeypatch, ("by-module", "avis_cli_plugin_mod"), ("by-callable", "avis_cli_plugin_fn:setup"))
    assert registry.load_plugins() == ["by-module", "by-callable"]
    assert registry.load_plugins() == []  # each entry point is loaded once
    from derivations.designs.tcn25 import tcn25_pid

    assert registry.design_function("my-table", "plugin-pid") is tcn25_pid
    assert registry.available("my-table")[0] == "plugin-pid" and "plugin-generic" in registry.available("my-table")
    assert registry.design_source("tcn25", "plugin-generic") == "generic"
    res = run("designs", str(_rig_copy(tmp_path)))
    assert res.exit_code == 0, res.output
    assert "plugin-pid" in res.output and "[generic] A plug-in's generic design." in res.output


@pytest.mark.parametrize("value,needle", [("avis_cli_plugin_missing", "ModuleNotFoundError"),
                                          ("avis_cli_plugin_bad:setup", "ZeroDivisionError")])
def test_broken_entry_point_is_exit_2_naming_it(run, registry, tmp_path, monkeypatch, value, needle):
    (tmp_path / "avis_cli_plugin_bad.py").write_text("def setup():\n    1 / 0\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    _fake_entry_points(monkeypatch, ("broken", value))
    monkeypatch.setattr(registry, "_plugins_scanned", False)
    res = run("designs", "stage-on-avis")
    assert res.exit_code == 2, res.output
    assert f"entry point 'broken = {value}'" in res.output and needle in res.output


def _long_name(tmp_path):
    return tmp_path / ("a" * 5000 + ".toml")


@pytest.mark.parametrize("case", ["not-utf8", "deep", "directory", "name-too-long", "missing", "bad-unit"])
def test_bad_rig_file_is_exit_2_with_the_path(run, tmp_path, case):
    from avis_design import rigs

    text = rigs.builtin_path("tcn25").read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    if case == "not-utf8":
        path.write_bytes(b"\xff\xfe" + text.encode())
    elif case == "deep":
        path.write_text(text + "\n[designs.deep]\nkind = " + "[" * 5000 + "]" * 5000 + "\n")
    elif case == "directory":
        path.mkdir()
    elif case == "name-too-long":
        path = _long_name(tmp_path)
    elif case == "bad-unit":
        path.write_text(text.replace('unit = "N/mm"', 'unit = "kg"', 1))
    res = run("check", str(path))
    assert res.exit_code == 2, res.output
    assert str(path) in res.output and "Traceback" not in res.output and "internal error" not in res.output


@pytest.mark.parametrize("case", ["not-json", "deep", "not-utf8", "directory", "name-too-long", "newer-version"])
def test_bad_controller_file_is_exit_2_with_the_path(run, tmp_path, case):
    import control

    from avis_design import export
    from avis_design.controller import Controller, Signal

    path = tmp_path / "c.json"
    lag = Controller(control.ss([[-10.0]], [[1.0]], [[10.0]], [[0.0]]), "lag", "some-rig", (Signal("y", "m"),),
                     (Signal("u", "N"),))
    export.write_json(lag, path, fs_hz=1000.0)
    assert run("verify", str(path)).exit_code == 0
    if case == "not-json":
        path.write_text("{", encoding="utf-8")
    elif case == "deep":
        path.write_text("[" * 100_000 + "]" * 100_000, encoding="utf-8")
    elif case == "not-utf8":
        path.write_bytes(b"\xff" + path.read_bytes())
    elif case == "directory":
        path = tmp_path / "dir.json"
        path.mkdir()
    elif case == "name-too-long":
        path = tmp_path / ("c" * 5000 + ".json")
    else:
        doc = json.loads(path.read_text())
        doc["format_version"] = 99
        path.write_text(json.dumps(doc))
    res = run("verify", str(path))
    assert res.exit_code == 2, res.output
    assert str(path) in res.output and "Traceback" not in res.output


def _failing_design(exc):
    def design(rig, *, zeta: float = 1.0):
        """Raises; for the exit-code tests."""
        if exc == "scipy":  # a ValueError raised inside the library: a numerical failure
            import numpy as np
            import scipy.linalg

            scipy.linalg.solve(np.eye(2), np.ones(3))
        raise exc

    return design


@pytest.mark.parametrize("exc,code,needle", [
    (ZeroDivisionError("division by zero"), 3, "internal error: ZeroDivisionError"),
    (RecursionError("maximum recursion depth exceeded"), 3, "internal error: RecursionError"),
    (KeyError("x1"), 3, "internal error: KeyError"),
    ("synthesis", 1, "failed: SynthesisError"),
    ("linalg", 1, "failed: LinAlgError"),
    ("not-applicable", 2, "error: the rig has no collocated pairs"),
    (ValueError("zeta must be in (0, 5], got 7"), 2, "error: zeta must be in (0, 5]"),
    ("scipy", 1, "failed: DesignFailure: test-failing on stage-on-avis: ValueError in scipy."),
    ("synthesis-input", 2, "error: nmeas must be"),
])
def test_exit_codes_of_failures_inside_a_design(run, registry, tmp_path, exc, code, needle):
    import numpy as np

    from avis_design.synthesis.hinfinity import SynthesisError, SynthesisInputError

    exc = {"synthesis": SynthesisError("no controller with gamma < 1e6"),
           "synthesis-input": SynthesisInputError("nmeas must be a positive count, got 0"),
           "linalg": np.linalg.LinAlgError("Singular matrix"),
           "not-applicable": registry.DesignNotApplicable("the rig has no collocated pairs")}.get(exc, exc)
    registry.register("stage-on-avis", "test-failing")(_failing_design(exc))
    res = run("design", "stage-on-avis", "--controller", "test-failing", "-o", str(tmp_path / "o"))
    assert res.exit_code == code, res.output
    assert needle in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_design_option_of_the_wrong_type_is_refused(run, tmp_path):
    res = run("design", "stage-on-avis", "--controller", "skyhook", "-O", "zeta=high", "-o", str(tmp_path / "o"))
    assert res.exit_code == 2 and "design option 'zeta'" in res.output and "expected a number" in res.output


def test_own_derivation_needs_trust_derivation(run, tmp_path):
    from pathlib import Path

    import derivations.tcn25

    (tmp_path / "avis_cli_own_derivation.py").write_text(Path(derivations.tcn25.__file__).read_text(), encoding="utf-8")
    path = _rig_copy(tmp_path, name="own.toml")
    path.write_text(path.read_text().replace('derivation = "derivations.tcn25"',
                                             'derivation = "avis_cli_own_derivation"'))
    refused = run("designs", str(path))
    assert refused.exit_code == 2 and str(path) in refused.output and "--trust-derivation" in refused.output
    trusted = run("--trust-derivation", "designs", str(path))
    assert trusted.exit_code == 0, trusted.output
    assert trusted.output.startswith("my-table")


def test_numerical_failure_of_the_margins_is_exit_1_not_bad_input(run, tmp_path, monkeypatch):
    """A margin computation that fails inside numpy on our own design is a numerical failure."""
    import numpy as np

    from avis_design import margins

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(margins, "rig_loop_margins", broken)
    res = run("design", "stage-on-avis", "--controller", "skyhook", "--fs", "5000", "-o", str(tmp_path))
    assert res.exit_code == 1, res.output
    assert "failed" in res.output and "SVD did not converge" in res.output
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("suffix", ["csv", "uff"])
def test_frf_command_writes_the_model_frf_that_reads_back(run, tmp_path, suffix):
    import numpy as np

    from avis_design.measured import model_frf, read_frf

    out = tmp_path / f"tcn25.{suffix}"
    res = run("frf", "tcn25", "-o", str(out), "--f-min", "2", "--f-max", "200", "--points", "30")
    assert res.exit_code == 0, res.output
    back = read_frf(out)
    ref = model_frf("tcn25", np.geomspace(2, 200, 30))
    assert back.outputs == ref.outputs and back.inputs == ref.inputs
    np.testing.assert_allclose(back.response, ref.response, rtol=1e-12, atol=1e-12 * abs(ref.response).max())


@pytest.mark.parametrize("args,needle", [
    (["-o", "x.dat"], "x.dat"),
    (["-o", "x.csv", "--f-min", "0"], "--f-min"),
    (["-o", "x.csv", "--output", "no_such_sensor"], "no_such_sensor"),
])
def test_frf_command_bad_arguments_are_exit_2(run, tmp_path, args, needle):
    args = [str(tmp_path / a) if a.startswith("x.") else a for a in args]
    res = run("frf", "stage-on-avis", *args)
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert not list(tmp_path.iterdir())


def test_identify_command_fits_back_and_writes_a_loadable_rig_file(run, tmp_path):
    """frf -> identify round trip: a 3 % offset start on one motor constant is fitted back."""
    from avis_design import rigs

    data = tmp_path / "m.npz"
    assert run("frf", "tcn25", "-o", str(data), "--f-min", "0.5", "--f-max", "50", "--points", "25").exit_code == 0
    truth = rigs.load("tcn25").values["tau1"]
    out = tmp_path / "fitted.toml"
    res = run("identify", "tcn25", "--frf", str(data), "--param", "tau1", "-o", str(out))
    assert res.exit_code == 0, res.output
    assert "tau1" in res.output and f"wrote {out}" in res.output
    fitted = rigs.load(out)
    assert fitted.values["tau1"] == pytest.approx(truth, rel=1e-6)
    assert fitted.parameters["tau1"].source.startswith("identified: m.npz")
    again = run("identify", "tcn25", "--frf", str(data), "--param", "tau1", "-o", str(out))
    assert again.exit_code == 2 and "exists" in again.output


@pytest.mark.parametrize("args,needle", [
    (["--param", "tua1"], "tau1"),  # did-you-mean
    (["--param", "tau1", "--frf", "missing.csv"], "missing.csv"),
])
def test_identify_command_bad_input_is_exit_2(run, tmp_path, args, needle):
    data = tmp_path / "m.csv"
    run("frf", "tcn25", "-o", str(data), "--f-min", "1", "--f-max", "10", "--points", "5")
    if "--frf" not in args:
        args = ["--frf", str(data), *args]
    else:
        args = [str(tmp_path / a) if a.endswith(".csv") else a for a in args]
    res = run("identify", "tcn25", *args)
    assert res.exit_code == 2, res.output
    assert needle in res.output


def test_design_reduce_exports_the_reduced_controller_rechecked(run, tmp_path):
    res = run("design", "stage-on-avis", "--controller", "hinf", "--reduce", "8", "-o", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "controller reduced from 14 to 8 states" in res.output and "closed loop stable" in res.output
    data = json.loads((tmp_path / "stage-on-avis_hinf.json").read_text())
    assert data["metadata"]["figures"]["reduced_from_states"] == 14
    bad = run("design", "stage-on-avis", "--controller", "hinf", "--reduce", "0", "-o", str(tmp_path / "b"))
    assert bad.exit_code == 2 and "--reduce" in bad.output


def test_design_frf_checks_the_loop_on_the_measurement(run, tmp_path):
    """The model's own FRF as the 'measurement': the measured-plant loop agrees with the model."""
    data = tmp_path / "m.npz"
    assert run("frf", "stage-on-avis", "-o", str(data), "--f-min", "0.5", "--f-max", "2000",
               "--points", "300").exit_code == 0
    res = run("design", "stage-on-avis", "--controller", "skyhook", "--frf", str(data), "-o", str(tmp_path / "o"))
    assert res.exit_code == 0, res.output
    assert "measur" in res.output.lower()
    missing = run("design", "stage-on-avis", "--controller", "skyhook", "--frf", str(tmp_path / "no.csv"),
                  "-o", str(tmp_path / "p"))
    assert missing.exit_code == 2 and "no.csv" in missing.output


# --- derive --format json: every sensor row --------------------------------------------------

STRANGER = __import__("pathlib").Path(__file__).resolve().parent / "data" / "stranger"

GAP_SENSOR = """
[[sensors]]
name = "gap"
kind = "relative_displacement"
body = "table"
at = ["a_t", 0, "z_t"]
direction = [0, 0, 1]
unit = "m"
"""


def _json_rows(run, rig):
    import sympy as sp

    res = run("derive", str(rig), "--format", "json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    subs = {sp.Symbol(k): v for k, v in doc["parameters"].items()}

    def num(rows):
        vals = [[float(sp.sympify(e).subs(subs)) for e in row] for row in rows]
        return np.array(vals, dtype=float).reshape(len(rows), -1)

    return doc, num


def test_derive_json_keeps_accelerometer_and_floor_rows(run, tmp_path):
    """The engine's accelerometer at (xf, yf, 0), CoM at (cx, cy, cz), reads S_acc times the vertical
    acceleration of its point, u = t + theta x r (r = at - com): Ca = S_acc [0, 0, 1, r_y, -r_x, 0]
    (Cq = Cv = 0).  A relative displacement sensor (table to floor) added to the two-body microscope
    has a floor row C0q, and a rigid floor displacement at DC (q = K^-1 K0 x0) leaves it reading 0:
    Cq K^-1 K0 + C0q = 0, all from the file's strings.  Both sets equal the model's numeric rows."""
    from avis_design import rigs

    doc, num = _json_rows(run, STRANGER / "engine_mount.toml")
    assert "Ca" in doc["conventions"]["sensors"]
    acc = doc["sensors"]["acc"]
    assert set(acc) == {"unit", "Cq", "Cv", "Ca", "C0q", "C0v"} and acc["C0q"] == acc["C0v"] == []
    p = doc["parameters"]
    r = np.array([p["xf"] - p["cx"], p["yf"] - p["cy"], -p["cz"]])
    np.testing.assert_allclose(num([acc["Ca"]])[0], p["S_acc"] * np.array([0, 0, 1, r[1], -r[0], 0]), rtol=1e-12)
    assert not num([acc["Cq"], acc["Cv"]]).any()
    rig = tmp_path / "microscope_gap.toml"
    rig.write_text((STRANGER / "microscope.toml").read_text() + GAP_SENSOR)
    doc, num = _json_rows(run, rig)
    gap = doc["sensors"]["gap"]
    Cq, C0q = num([gap["Cq"]]), num([gap["C0q"]])
    K, K0 = num(doc["matrices"]["K"]), num(doc["matrices"]["K0"])
    assert np.abs(C0q).max() == pytest.approx(1.0) and np.abs(Cq).max() > 0
    np.testing.assert_allclose(Cq @ np.linalg.solve(K, K0) + C0q, 0.0, atol=1e-12)
    numeric = rigs.load(rig).derive("kane").numeric()
    names = list(doc["sensors"])
    for attr, key in (("Cq", "sensors_q"), ("Cv", "sensors_v"), ("Ca", "sensors_a"), ("C0q", "sensors_0q"),
                      ("C0v", "sensors_0v")):
        rows = num([doc["sensors"][s][attr] for s in names])
        want = getattr(numeric, key)  # None: no sensor has that row
        np.testing.assert_allclose(rows, np.zeros(rows.shape) if want is None else want, rtol=1e-12, atol=1e-15,
                                   err_msg=attr)


# --- identify: structurally zero channels, spread bounds -------------------------------------

PLANAR = STRANGER.parent / "planar_two_axis.toml"


def test_identify_command_skips_structurally_zero_channels(run, tmp_path):
    """The two-axis rig's cross channels gx/az, gz/ax are 0 in the model: reported as skipped,
    no nan anywhere in the output."""
    data = tmp_path / "m.npz"
    assert run("frf", str(PLANAR), "-o", str(data), "--f-min", "1", "--f-max", "20", "--points", "30").exit_code == 0
    res = run("identify", str(PLANAR), "--frf", str(data), "--param", "k_z")
    assert res.exit_code == 0, res.output
    assert "gx/az: structurally zero (skipped)" in res.output and "gz/ax: structurally zero (skipped)" in res.output
    assert "nan" not in res.output and "gz/az:" in res.output


def test_identify_command_on_a_spread_bound_exits_1_and_writes_nothing(run, tmp_path):
    """True k_z = 3.6 kN/m lies outside the file's spread 2.7..3.3: exit 1, the warning printed
    once, nothing written; --allow-bound writes it marked as a bound; --no-bounds fits 3.6."""
    from avis_design import rigs

    true = tmp_path / "true.toml"
    true.write_text(PLANAR.read_text().replace("k_z = { value = 3.0,", "k_z = { value = 3.6,"))
    data = tmp_path / "m.npz"
    assert run("frf", str(true), "-o", str(data), "--f-min", "1", "--f-max", "20", "--points", "30").exit_code == 0
    out = tmp_path / "fit.toml"
    res = run("identify", str(PLANAR), "--frf", str(data), "--param", "k_z", "-o", str(out))
    assert res.exit_code == 1, res.output
    assert res.output.count("ended on a spread bound") == 1
    assert "bound, not an estimate; nothing written" in res.output and "--no-bounds" in res.output
    assert not out.exists()
    res = run("identify", str(PLANAR), "--frf", str(data), "--param", "k_z", "-o", str(out), "--allow-bound")
    assert res.exit_code == 0, res.output
    line = next(ln for ln in out.read_text().splitlines() if ln.startswith("k_z"))
    assert "ended on spread bound 3.3 kN/m: not an estimate" in line
    res = run("identify", str(PLANAR), "--frf", str(data), "--param", "k_z", "-o", str(out), "--no-bounds", "--force")
    assert res.exit_code == 0 and "warning" not in res.output, res.output
    assert rigs.load(out).values["k_z"] == pytest.approx(3.6e3, rel=1e-8)


def test_designs_marks_kinds_that_do_not_apply(run):
    """An accelerometer-only rig: skyhook and pid are listed with the reason the design itself gives."""
    res = run("designs", str(STRANGER / "microscope.toml"))
    assert res.exit_code == 0, res.output
    sky = res.output.split("  skyhook")[1].split("\n  pid")[0]
    assert "not applicable:" in sky and "velocity sensor" in sky
    assert "not applicable" not in res.output.split("  hinf")[1].split("\n  mu")[0]
