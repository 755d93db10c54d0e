"""Scene files (dem_jax.config): validation errors name the key, overrides, campaign resume.

Engine: none (configuration layer only)."""

import json
import os

import pytest

from dem_jax import config
from dem_jax.config import ConfigError, Key

SCHEMA = {
    "sample": {"n": Key(int, 100, "grains", lo=1),
               "d_min": Key(float, 1e-3, "smallest diameter", "m", lo=0, open_lo=True)},
    "run": {"law": Key(str, "linear", choices=("linear", "hertz")),
            "w": Key(float, 0.0, "water content", "-", lo=0, hi=0.3),
            "sigma": Key(list, [300.0], "normal stresses", "Pa", lo=0, open_lo=True),
            "vtu": Key(bool, True)},
}


def test_defaults_and_values():
    c = config.validate({"scene": "x", "sample": {"n": 5}}, SCHEMA, "x")
    assert c["sample"] == {"n": 5, "d_min": 1e-3}
    assert c["run"]["law"] == "linear" and c["run"]["sigma"] == [300.0]
    c = config.validate({"sample": {"d_min": 2}}, SCHEMA, "x")  # an int is a valid float
    assert c["sample"]["d_min"] == 2.0 and isinstance(c["sample"]["d_min"], float)


@pytest.mark.parametrize("raw, match", [
    ({"sample": {"n": 0.5}}, r"sample\.n: expected an integer >= 1, got 0.5"),
    ({"sample": {"n": 0}}, r"sample\.n: expected an integer >= 1"),
    ({"sample": {"d_min": -1e-3}}, r"sample\.d_min: expected a number > 0 \[m\]"),
    ({"sample": {"d_min": "1mm"}}, r"sample\.d_min: expected a number"),
    ({"run": {"w": 1.5}}, r"run\.w: expected a number >= 0 and <= 0.3"),
    ({"run": {"w": float("nan")}}, r"run\.w"),
    ({"run": {"law": "herz"}}, r"run\.law: expected one of 'linear', 'hertz'"),
    ({"run": {"vtu": 1}}, r"run\.vtu: expected true or false"),
    ({"run": {"sigma": [300, -1]}}, r"run\.sigma: expected a list of numbers > 0"),
    ({"sample": {"dmin": 1e-3}}, r"unknown key 'sample\.dmin' \(did you mean 'd_min'\?\)"),
    ({"sampel": {}}, r"unknown key 'sampel' \(did you mean 'sample'\?\)"),
    ({"sample": 3}, r"sample: expected a table"),
    ({"campaign": {"run.w": [0.0, 2.0]}}, r"campaign\.run\.w: expected a number"),
    ({"campaign": {"run.x": [1]}}, r"unknown key 'run\.x'"),
    ({"campaign": {"run.w": 0.01}}, r"campaign\.run\.w: expected a non-empty list"),
])
def test_errors_name_the_key(raw, match):
    with pytest.raises(ConfigError, match=match):
        config.validate(raw, SCHEMA, "x")


def test_required_key():
    schema = {"t": {"k": Key(float, doc="needed")}}
    with pytest.raises(ConfigError, match=r"t\.k: missing; expected a number"):
        config.validate({}, schema, "x")


def test_overrides():
    assert config.parse_override("run.w=0.01") == ("run.w", 0.01)
    assert config.parse_override("run.law=hertz") == ("run.law", "hertz")
    assert config.parse_override("run.sigma=[200, 400]") == ("run.sigma", [200, 400])
    assert config.parse_override("run.vtu=false") == ("run.vtu", False)
    with pytest.raises(ConfigError, match="table.key=value"):
        config.parse_override("w=0.01")
    raw = {"run": {"w": 0.0}}
    new = config.apply_overrides(raw, ["run.w=0.02", "sample.n=7"])
    assert new == {"run": {"w": 0.02}, "sample": {"n": 7}} and raw == {"run": {"w": 0.0}}


def test_campaign_runs():
    c = config.validate({"campaign": {"run": {"w": [0.0, 0.01]}, "sample.n": [10, 20, 30]}},
                        SCHEMA, "x")
    rs = config.runs(c)
    assert len(rs) == 6 and len({label for label, _ in rs}) == 6
    assert {(r["run"]["w"], r["sample"]["n"]) for _, r in rs} == {
        (w, n) for w in (0.0, 0.01) for n in (10, 20, 30)}
    assert all("campaign" not in r for _, r in rs)


class _Scene:
    """A scene module stand-in that counts its runs and can be made to fail once."""
    SCHEMA = SCHEMA

    def __init__(self):
        self.calls, self.fail_at = [], None

    def run_config(self, cfg, out, progress=True):
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            self.fail_at = None
            raise KeyboardInterrupt  # an interruption mid-campaign
        self.calls.append((cfg["sample"]["n"], out))
        return {"n": cfg["sample"]["n"], "twice": 2.0 * cfg["sample"]["n"]}


def test_campaign_resumes(tmp_path, monkeypatch):
    scene = _Scene()
    monkeypatch.setattr(config, "scene_module", lambda name: scene)
    path = tmp_path / "c.toml"
    path.write_text('scene = "x"\n[campaign]\n"sample.n" = [1, 2, 3]\n')
    out = tmp_path / "out"
    scene.fail_at = 2
    with pytest.raises(KeyboardInterrupt):
        config.run(path, out=str(out), progress=False)
    assert [n for n, _ in scene.calls] == [1, 2]
    res = config.run(path, out=str(out), progress=False)  # resumes: only the third runs
    assert [n for n, _ in scene.calls] == [1, 2, 3]
    assert [r["twice"] for r in res] == [2.0, 4.0, 6.0]
    assert sorted(os.listdir(out)) == ["config.json", "n=1", "n=2", "n=3"]
    assert json.load(open(out / "n=3" / "result.json"))["run"] == "n=3"


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        config.read(tmp_path / "none.toml")
    p = tmp_path / "bad.toml"
    p.write_text("scene = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        config.read(p)
    p.write_text("[sample]\nn = 3\n")
    with pytest.raises(ConfigError, match="must name its scene"):
        config.load(p)


def _cli(*args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "dem_jax.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_run_list_and_errors(tmp_path):
    r = _cli("run", "--list")
    assert r.returncode == 0 and "low_stress_shear_quick.toml" in r.stdout
    r = _cli("run", str(tmp_path / "none.toml"))
    assert r.returncode == 2 and "not found" in r.stderr
    p = tmp_path / "bad.toml"
    p.write_text('scene = "direct_shear"\n[shear]\nvelocity = 0\n')
    r = _cli("run", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "shear.velocity: expected a number > 0 [m/s]" in r.stderr
    r = _cli("run", "low_stress_shear_quick.toml", "--set", "shear.sigma=abc", "--out",
             str(tmp_path / "o"))
    assert r.returncode == 2 and "shear.sigma: expected a number" in r.stderr
    assert "jax" not in r.stderr.lower() or "Traceback" not in r.stderr


_MOCK_SCENE = '''
import json, os
from dem_jax.config import Key
SCHEMA = {"sample": {"n": Key(int, 1, lo=1)}, "run": {"w": Key(float, 0.0, lo=0, hi=1)},
          "output": {"progress": Key(bool, False)}}

def prepare_texture(cfg, cache_dir=None, progress=True):
    path = os.path.join(cache_dir, "texture.json")
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    with open(os.path.join(cache_dir, "prepared.log"), "a") as f:
        f.write(f"{os.getpid()}\\n")
    with open(path, "w") as f:
        json.dump({"base": 10.0}, f)
    return {"base": 10.0}

def run_config(cfg, out, progress=True):
    tex = prepare_texture(cfg, os.path.dirname(os.path.abspath(out)))
    n, w = cfg["sample"]["n"], cfg["run"]["w"]
    kill = os.path.join(os.path.dirname(os.path.abspath(out)), f"kill_{n}_{w:g}")
    if os.path.exists(kill):
        os.remove(kill)
        os._exit(9)  # a killed worker: nothing written
    with open(os.path.join(out, "threads.txt"), "w") as f:
        f.write(str(os.environ.get("DEM_JAX_THREADS")))
    return {"n": n, "w": w, "tau": tex["base"] * n + w}

def summarize(cfg, results, out):
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump([r["tau"] for r in results], f)
'''


def test_campaign_jobs_match_serial_and_resume(tmp_path, monkeypatch):
    """--jobs 2: spawned workers give the serial results; the shared texture is made once, by
    the parent, before the workers start; a killed worker leaves no result.json, the
    scheduling stops, and running the campaign again finishes it (finished runs skipped)."""
    import importlib
    (tmp_path / "_dj_mock_scene.py").write_text(_MOCK_SCENE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("DEM_JAX_THREADS", raising=False)
    scene = importlib.import_module("_dj_mock_scene")
    monkeypatch.setattr(config, "scene_module", lambda name: scene)
    path = tmp_path / "c.toml"
    path.write_text('scene = "x"\n[campaign]\n"sample.n" = [1, 2]\n"run.w" = [0.0, 0.5]\n')
    serial = config.run(path, out=str(tmp_path / "s"), progress=False)
    par = tmp_path / "p"
    par.mkdir()
    (par / "kill_1_0.5").write_text("")  # the second run's worker dies once
    with pytest.raises(RuntimeError, match="w=0.5"):
        config.run(path, out=str(par), progress=False, jobs=2)
    assert not (par / "n=1_w=0.5" / "result.json").exists()
    assert (par / "n=1_w=0" / "result.json").exists() and not (par / "summary.json").exists()
    first = os.path.getmtime(par / "n=1_w=0" / "result.json")
    res = config.run(path, out=str(par), progress=False, jobs=2)
    assert res == serial and [r["run"] for r in res] == [r for r, _ in config.runs(
        config.load(path))]
    assert os.path.getmtime(par / "n=1_w=0" / "result.json") == first  # skipped on resume
    assert (par / "summary.json").read_text() == (tmp_path / "s" / "summary.json").read_text()
    assert (par / "prepared.log").read_text() == f"{os.getpid()}\n"  # once, in this process
    assert (par / "n=2_w=0.5" / "threads.txt").read_text() == str(max(1, config.cpu_count() // 2))
    assert not [f for f in os.listdir(par / "n=1_w=0.5") if ".tmp" in f]
    with pytest.raises(ConfigError, match="campaign.jobs"):
        config.run(path, out=str(par), overrides=["campaign.jobs=0"])
    assert config.load(path, ["campaign.jobs=2"])["jobs"] == 2
