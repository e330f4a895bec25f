"""The avis-design CLI: return codes, messages and files written."""

import json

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
