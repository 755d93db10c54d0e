"""The notebooks in notebooks/ run top to bottom at their tiny size and are stored without
outputs. Engine: JAX (the notebooks' runs name engine="jax" or use calibration.sweep).

Each notebook is executed by nbclient in a fresh kernel of THIS interpreter (a kernelspec
written for the test, found first through JUPYTER_PATH, so that a user's own 'python3'
kernelspec cannot substitute another Python), with DEM_JAX_NOTEBOOK_SIZE=tiny, the
repository root on PYTHONPATH (the package is also importable when installed editable) and
a temporary working directory. A first cell added in memory checks the kernel's interpreter.
"""

import glob
import json
import os
import sys

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
KERNEL = "dem_jax_tests"


def test_the_notebooks_are_there():
    names = {os.path.basename(p) for p in NOTEBOOKS}
    assert {"quick_start.ipynb", "water_sweep.ipynb"} <= names
    readme = open(os.path.join(ROOT, "notebooks", "README.md")).read()
    for n in names:
        assert n in readme, f"notebooks/README.md does not list {n}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for k, c in enumerate(nb.cells):
        if c.cell_type == "code":
            assert c.outputs == [] and c.execution_count is None, \
                f"{os.path.basename(path)} cell {k} is stored with outputs"
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "DEM_JAX_NOTEBOOK_SIZE" in first.source, "the size switch must be the first code cell"


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """Environment for the kernels: a kernelspec running sys.executable, the tiny size, the
    repository importable."""
    d = tmp_path_factory.mktemp("jupyter")
    spec = d / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "dem_jax tests", "language": "python"}))
    env = {"JUPYTER_PATH": str(d) + os.pathsep + os.environ.get("JUPYTER_PATH", ""),
           "DEM_JAX_NOTEBOOK_SIZE": "tiny", "MPLBACKEND": "Agg",
           "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return env


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_runs_at_tiny_size(path, kernel_env, tmp_path, monkeypatch):
    for k, v in kernel_env.items():
        monkeypatch.setenv(k, v)
    nb = nbformat.read(path, as_version=4)
    want = os.path.realpath(sys.executable)
    nb.cells.insert(0, nbformat.v4.new_code_cell(
        "import os, sys\n"
        f"assert os.path.realpath(sys.executable) == {want!r}, sys.executable\n"
        "assert os.environ['DEM_JAX_NOTEBOOK_SIZE'] == 'tiny'"))
    client = nbclient.NotebookClient(nb, kernel_name=KERNEL, timeout=600,
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError (with the cell and traceback) on failure
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
