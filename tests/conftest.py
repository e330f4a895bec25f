import os

import matplotlib
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# the suite derives for real: a fresh on-disk model cache per test run
if "AVIS_DESIGN_CACHE" not in os.environ:
    import tempfile

    os.environ["AVIS_DESIGN_CACHE"] = tempfile.mkdtemp(prefix="avis_design_cache_")
matplotlib.use("Agg")


@pytest.fixture(scope="session")
def stage_rig():
    from avis_design import rigs

    return rigs.load("stage-on-avis")


@pytest.fixture(scope="session")
def stage_kane(stage_rig):
    return stage_rig.derive("kane")


@pytest.fixture(scope="session")
def stage_newton(stage_rig):
    return stage_rig.derive("newton")


# Per-rig test modules set RIG = "<rig id>" and get these three (module-scoped) fixtures.
@pytest.fixture(scope="module")
def rig(request):
    from avis_design import rigs

    return rigs.load(request.module.RIG)


@pytest.fixture(scope="module")
def kane(rig):
    return rig.derive("kane")


@pytest.fixture(scope="module")
def newton(rig):
    return rig.derive("newton")


@pytest.fixture
def run_notebook(tmp_path, monkeypatch):
    """Execute a percent-format notebook in ``notebooks/`` as a script; returns its output dir.

    ``run_notebook("feaf.py")`` runs with AVIS_NOTEBOOK_OUT = a fresh tmp dir and the Agg
    backend and returns that directory (the notebook writes its figures there).
    """
    import runpy
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "notebooks"

    def run(name: str) -> Path:
        import matplotlib.pyplot as plt

        monkeypatch.setenv("AVIS_NOTEBOOK_OUT", str(tmp_path))
        monkeypatch.setenv("MPLBACKEND", "Agg")
        try:
            runpy.run_path(str(root / name), run_name="__main__")
        finally:
            plt.close("all")
        return tmp_path

    return run
