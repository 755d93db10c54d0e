"""The direct shear scene (scene B set-up) from its scene files. Engine: JAX (the native
engine does not cover shear-box walls yet; the scene's 'auto' picks the JAX engine)."""

import json
import os

import h5py
import numpy as np
import pytest

from dem_jax import config
from dem_jax.config import ConfigError
from dem_jax.scenes import direct_shear as ds


@pytest.mark.parametrize("name", ["low_stress_shear.toml", "low_stress_shear_quick.toml"])
def test_shipped_configs_validate(name):
    assert name in config.shipped()
    cfg = config.load(name)
    assert cfg["scene"] == "direct_shear"
    runs = config.runs(cfg)
    if name == "low_stress_shear.toml":  # the thesis campaign: 3 sigma x 5 w, table 3.4
        assert len(runs) == 15 and cfg["sample"]["n"] == 7307
        assert cfg["contact"] == dict(K_n=1e3, alpha_n=0.8, mu=0.4, mu_wall=0.0, K_t=1.0,
                                      dt=1e-6, dt_fraction=0.05, mass_factor=1.0)
        assert sorted({r["liquid"]["w"] for _, r in runs})[1] == pytest.approx(0.001)


def test_config_errors_name_the_key(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('scene = "direct_shear"\n[shear]\nsigma = -300.0\n')
    with pytest.raises(ConfigError, match=r"shear\.sigma: expected a number > 0 \[Pa\]"):
        config.load(p)
    with pytest.raises(ConfigError, match=r"liquid\.model: expected one of 'RAY'"):
        config.load("low_stress_shear_quick.toml", ["liquid.model=RAYS"])
    p.write_text('scene = "direct_shea"\n')
    with pytest.raises(ConfigError, match="unknown scene 'direct_shea'"):
        config.load(p)


@pytest.mark.slow
def test_wet_box_is_stronger_than_dry_and_campaign_resumes(tmp_path):
    """A small shear box run from a scene file as a user runs it: dry and w = 1 % at
    σ = 300 Pa on the same texture; the wet steady τ exceeds the dry one; outputs are
    written; running the campaign again skips the finished runs (resume)."""
    p = tmp_path / "small.toml"
    p.write_text("""scene = "direct_shear"
[sample]
n = 120
[cell]
diameter = 10e-3
[shear]
sigma = 300.0
velocity = 0.05
distance = 0.6
window = 0.3
frames = 12
settle = 0.002
[output]
progress = false
[campaign]
"liquid.w" = [0.0, 0.01]
""")
    out = tmp_path / "out"
    res = config.run(p, out=str(out), progress=False)
    dry, wet = res
    assert dry["w"] == 0.0 and wet["w"] == 0.01 and dry["engine"] == "jax"
    assert wet["Z_L"] > 2.0 and dry["Z_L"] == 0.0
    assert wet["tau_steady"] > dry["tau_steady"] + 2 * (wet["tau_sem"] + dry["tau_sem"])
    assert abs(dry["sigma_measured"] - 300.0) < 60.0  # the lid carries the load
    run = out / "w=0.01"
    with h5py.File(run / "shear.h5") as f:
        assert f["tau"].attrs["unit"] == "Pa" and f["tau"].shape == (12,)
        assert json.loads(f.attrs["config"])["liquid"]["w"] == 0.01
    assert (run / "shear.png").exists() and (run / "final.vtu").exists()
    assert any(n.startswith("texture_") for n in os.listdir(out))  # one texture, shared
    mtime = os.path.getmtime(run / "result.json")
    again = config.run(p, out=str(out), progress=False)
    assert os.path.getmtime(run / "result.json") == mtime
    assert [r["tau_steady"] for r in again] == [r["tau_steady"] for r in res]


def test_schedule_and_load():
    cfg = config.load("low_stress_shear_quick.toml")
    info = dict(d_mean=1.65e-3, section=np.pi * 8e-3**2, m_lid=1e-3, lid=3)
    n_settle, every, frames = ds.schedule(cfg, info, 4e-6)
    assert n_settle == round(0.005 / 4e-6) and frames == 30
    assert every * frames * 4e-6 * 0.02 == pytest.approx(1.5 * 1.65e-3, rel=0.05)
