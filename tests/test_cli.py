"""The ``dem-jax`` command and the cost of ``import dem_jax`` (issue 12, items 3 and 4).

Everything runs in subprocesses (the default float32, a fresh interpreter), from a temporary
working directory so that a command that wrongly starts a run or writes files is seen.
Timing is not tested here (benchmarks/import_time.py prints it); what is tested is which
modules get loaded.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SUBCOMMANDS = ("deposit", "wet", "impact", "janssen", "capillary")


def _env():
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("JAX_ENABLE_X64", None)
    return env


def cli(*args, cwd, timeout=60):
    return subprocess.run([sys.executable, "-m", "dem_jax.cli", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _modules_after(code, cwd):
    """Names of the modules loaded after running ``code`` in a fresh interpreter."""
    probe = code + "\nimport sys, json\nprint(json.dumps(sorted(sys.modules)))\n"
    r = subprocess.run([sys.executable, "-c", probe], cwd=cwd, env=_env(), capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return set(json.loads(r.stdout.strip().splitlines()[-1]))


def test_help_lists_every_subcommand(tmp_path):
    r = cli("--help", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name in SUBCOMMANDS:
        assert f"    {name}" in r.stdout, (name, r.stdout)
    assert "usage: dem-jax" in r.stdout
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help_names_program_and_options_runs_nothing(tmp_path, name):
    r = cli(name, "--help", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: dem-jax {name} "), r.stdout
    assert "options:" in r.stdout and "-h, --help" in r.stdout
    assert not any(tmp_path.iterdir()), list(tmp_path.iterdir())  # no '--help' folder, no run


def test_deposit_options_documented(tmp_path):
    out = cli("deposit", "--help", cwd=tmp_path).stdout
    for opt in ("--n", "--out", "--max-time", "--seed", "--no-vtu"):
        assert opt in out


def test_bare_command_prints_usage_and_runs_nothing(tmp_path):
    r = cli(cwd=tmp_path, timeout=30)
    assert r.returncode == 2
    assert "usage: dem-jax" in r.stderr and "deposit" in r.stderr
    assert not any(tmp_path.iterdir())


def test_version(tmp_path):
    import dem_jax
    r = cli("--version", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == f"dem-jax {dem_jax.__version__}"


def test_unknown_subcommand_and_bad_value_are_usage_errors(tmp_path):
    r = cli("nope", cwd=tmp_path)
    assert r.returncode == 2 and "invalid choice: 'nope'" in r.stderr
    r = cli("deposit", "--n", "0", cwd=tmp_path)
    assert r.returncode == 2 and "--n" in r.stderr and "> 0" in r.stderr
    r = cli("deposit", "--n", "many", cwd=tmp_path)
    assert r.returncode == 2 and "--n" in r.stderr
    assert not any(tmp_path.iterdir())


def test_help_and_usage_errors_do_not_import_jax(tmp_path):
    for argv in (["--help"], ["deposit", "--help"], ["wet", "--help"], ["--version"], []):
        code = ("import sys\nfrom dem_jax import cli\n"
                f"try:\n    cli.main({argv!r})\nexcept SystemExit:\n    pass\n")
        mods = _modules_after(code, tmp_path)
        heavy = sorted(m for m in mods if m.split(".")[0] in ("jax", "jaxlib", "jax_md", "numpy"))
        assert not heavy, (argv, heavy[:5])


def test_scene_module_entry_point_is_the_same_parser(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dem_jax.scenes.wet", "--help"], cwd=tmp_path,
                       env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: dem-jax wet ") and "--n N" in r.stdout


def test_import_loads_no_unused_jax_md_module(tmp_path):
    mods = _modules_after("import dem_jax", tmp_path)
    assert "jax" not in mods  # the package namespace is lazy
    # the whole library (neighbour lists included) without jax-md's energy / rigid_body / nn
    mods = _modules_after("import dem_jax as dj\ndj.Simulation, dj.rollout, dj.native, dj.io",
                          tmp_path)
    assert "jax_md.partition" in mods
    for heavy in ("jax_md.energy", "jax_md.rigid_body", "jax_md.nn", "jax_md.simulate"):
        assert heavy not in mods, heavy


def test_jax_md_still_complete_after_import(tmp_path):
    code = ("import dem_jax.neighbor\nimport jax_md\nfrom jax_md import energy\n"
            "assert jax_md.energy is energy and callable(jax_md.rigid_body.RigidBody)\n"
            "assert jax_md.partition is dem_jax.neighbor.partition\n")
    mods = _modules_after(code, tmp_path)
    assert "jax_md.rigid_body" in mods


def test_public_names_resolve():
    import dem_jax as dj
    for name in dj.__all__:
        assert getattr(dj, name) is not None, name
    assert set(dj.__all__) <= set(dir(dj))
    assert dj.drivers.drive and dj.scenes.deposit.deposit
    with pytest.raises(AttributeError, match="no_such_name"):
        dj.no_such_name


def test_fmt_prints_plain_numbers():
    from dem_jax.cli import fmt
    assert fmt(np.float64(0.25)) == "0.25"
    assert fmt(np.int64(3)) == "3"
    assert fmt({"h0": np.float64(0.011), "n": np.int32(2)}) == "h0=0.011 n=2"
    assert fmt(list(zip(np.array([1e-5, 0.01]), np.array([0.5, 2.0])))) == \
        "[[1e-05, 0.5], [0.01, 2]]"
    assert "np." not in fmt([np.float32(1.5), np.bool_(True), None])


def test_tiny_runs_print_plain_numbers(tmp_path):
    r = cli("capillary", "fig.png", cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "fig.png").stat().st_size > 0
    r = cli("deposit", "--n", "30", "--max-time", "0.01", "--out", "dep", cwd=tmp_path,
            timeout=600)
    assert r.returncode == 0, r.stderr
    assert "compacity phi = " in r.stdout and "np." not in r.stdout
    assert (tmp_path / "dep" / "deposit.h5").exists() and (tmp_path / "dep" / "deposit.pvd").exists()
