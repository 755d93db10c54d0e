"""Every ```python block of README.md runs as pasted, each alone in a fresh interpreter, in
the library's default precision (float32: no x64), from an empty working folder; and every
``dem-jax SUBCOMMAND`` the README names exists (its ``--help`` works). Issue 12, item 8.

Sizes: a block runs as printed unless :data:`SMALLER` lists replacements for it (the test
checks that each replaced text is still in the block, so the README cannot drift from what
is run; only sizes and durations are ever replaced).
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()

# first line of a block -> [(text in the block, text run instead)]: sizes only
SMALLER = {
    "from dem_jax import prepare as pp": [
        ("prepare_sample(2000, ", "prepare_sample(250, "),
        ("hi=(15e-3, ", "hi=(6e-3, "),
        ("15e-3))", "6e-3))"),
    ],
}


def python_blocks(text=README):
    """[(line number, code)] of the ```python fenced blocks."""
    out = []
    for m in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
        out.append((text[:m.start()].count("\n") + 1, m.group(1)))
    return out


BLOCKS = python_blocks()


def _env():
    env = dict(os.environ, JAX_PLATFORMS="cpu", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("JAX_ENABLE_X64", None)
    return env


def test_readme_starts_with_its_two_commands():
    assert README.startswith("    make demo\n    make test\n")


def test_blocks_found():
    assert len(BLOCKS) >= 5
    firsts = [code.splitlines()[0] for _, code in BLOCKS]
    for key in SMALLER:
        assert key in firsts, f"SMALLER names a block that is gone: {key!r}"


@pytest.mark.parametrize("line,code", BLOCKS, ids=[f"block{k}" for k in range(len(BLOCKS))])
def test_python_block_runs_as_pasted(line, code, tmp_path):
    for old, new in SMALLER.get(code.splitlines()[0], []):
        assert old in code, f"README line {line}: {old!r} no longer in the block"
        code = code.replace(old, new)
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(),
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"README block at line {line} failed:\n{r.stderr[-4000:]}"


SUBCOMMANDS = sorted(set(re.findall(r"dem-jax ([a-z][a-z_-]*)", README)))


def test_readme_names_subcommands():
    assert "deposit" in SUBCOMMANDS


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_named_subcommand_exists(name, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dem_jax.cli", name, "--help"], cwd=tmp_path,
                       env=_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: dem-jax {name}")
    assert not any(tmp_path.iterdir())


def test_prepare_finds_lid_floor_and_cylinder_in_float32():
    """Found by the prepare block in float32: NumPy 2 casts the Python tolerance 1 - 1e-9 to
    float32 (= 1.0), so a float32 unit normal never passed `> 1 - 1e-9` and prepare_sample
    refused its own lid ('lid must index a plane wall of normal -Y')."""
    import types

    import jax.numpy as jnp
    import numpy as np

    import dem_jax as dj
    from dem_jax.prepare import _geometry
    f32 = jnp.float32
    W = (dj.plane_walls([[0, 0, 0], [0, 0.02, 0]], [[0, 1, 0], [0, -1, 0]], dtype=f32)
         + dj.cylinder_wall([0, 0, 0], [0, 1, 0], 3e-3, dtype=f32))
    assert W.normal.dtype == np.float32
    sim = types.SimpleNamespace(state=types.SimpleNamespace(walls=W))
    lid, floor_y, section = _geometry(sim, None, None, None)
    assert lid == 1 and floor_y == 0.0
    assert section == pytest.approx(np.pi * 3e-3**2, rel=1e-6)  # the cylinder's, not 1 m²
    assert _geometry(sim, 1, None, None)[0] == 1
