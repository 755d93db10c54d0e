"""Scenes as data: TOML scene files, their validation, and resumable campaigns.

A scene file names its scene and gives its parameters in SI units, grouped in tables::

    scene = "deposit"
    [sample]
    n = 3000            # grains
    d_min = 0.8e-3      # m

Each scene module (``dem_jax.scenes.<name>``) declares ``SCHEMA``, a dict of tables of
:class:`Key` (type, default, accepted range or choices, unit), and ``run_config(cfg, out,
progress)``. :func:`load` reads a file, applies ``--set table.key=value`` overrides and
validates every value at set-up, naming the key and the accepted range; unknown keys are
refused (with the closest accepted name), missing ones take their defaults.

A campaign (``[campaign]`` table: lists of values for some keys) runs the product of those
lists, one run per sub-folder; a run that finished left its ``result.json`` and is skipped
when the campaign is started again, so an interrupted campaign resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib
import itertools
import json
import math
import os
import tomllib
from typing import Any

REQUIRED = object()


class ConfigError(ValueError):
    """A scene file or override that does not validate; the message names the key."""


@dataclasses.dataclass(frozen=True)
class Key:
    """One parameter of a scene file.

    type: float | int | str | bool | list (a list of floats); lo/hi: accepted range
    (inclusive unless ``open_lo`` / ``open_hi``); choices: accepted values (str keys);
    unit: SI unit shown in messages and docs.
    """

    type: type
    default: Any = REQUIRED
    doc: str = ""
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    choices: tuple | None = None

    def describe(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = {float: "a number", int: "an integer", str: "a string", bool: "true or false",
                list: "a list of numbers"}[self.type]
        lo = "" if self.lo is None else f"{'>' if self.open_lo else '>='} {self.lo:g}"
        hi = "" if self.hi is None else f"{'<' if self.open_hi else '<='} {self.hi:g}"
        rng = " and ".join(r for r in (lo, hi) if r)
        unit = f" [{self.unit}]" if self.unit else ""
        return kind + (f" {rng}" if rng else "") + unit

    def check(self, name: str, value):
        """The validated value (ints accepted for floats); ConfigError otherwise."""
        bad = ConfigError(f"{name}: expected {self.describe()}, got {value!r}")
        if self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            value = float(value)
            if math.isnan(value):
                raise bad
            self._range(value, bad)
        elif self.type is int:
            if isinstance(value, bool) or not isinstance(value, int):
                if isinstance(value, float) and value.is_integer():
                    value = int(value)
                else:
                    raise bad
            self._range(value, bad)
        elif self.type is bool:
            if not isinstance(value, bool):
                raise bad
        elif self.type is str:
            if not isinstance(value, str):
                raise bad
        elif self.type is list:
            if not isinstance(value, list) or not value:
                raise bad
            out = []
            for v in value:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                    raise bad
                self._range(float(v), bad)
                out.append(float(v))
            value = out
        if self.choices is not None and value not in self.choices:
            raise bad
        return value

    def _range(self, v, bad):
        if self.lo is not None and (v < self.lo or (self.open_lo and v == self.lo)):
            raise bad
        if self.hi is not None and (v > self.hi or (self.open_hi and v == self.hi)):
            raise bad


def output_keys(precision: bool = True) -> dict:
    """The ``[output]`` table the scene files share: engine, (precision,) VTU, plots, progress."""
    keys = {"engine": Key(str, "auto", "engine", choices=("auto", "jax", "native"))}
    if precision:
        keys["precision"] = Key(str, "float32", "floating-point precision of the run (float64 "
                                "needs JAX's x64 mode)", choices=("float32", "float64"))
    keys.update(vtu=Key(bool, True, "final state as VTU"),
                plots=Key(bool, True, "PNG plots of the run"),
                progress=Key(bool, True, "progress bars"))
    return keys


def check_precision(cfg: dict) -> None:
    """``output.precision = 'float64'`` needs JAX's x64 mode: a ValueError naming the key."""
    if cfg["output"].get("precision") == "float64":
        import jax
        if not jax.config.jax_enable_x64:
            raise ValueError("output.precision = 'float64' needs JAX's x64 mode "
                             "(JAX_ENABLE_X64=1); accepted here: 'float32'")


class progress_bar:
    """A tqdm bar of ``total`` steps when ``enabled`` (closed on exit, also on error), else a
    do-nothing stand-in with the same ``update`` / ``set_postfix``."""

    def __init__(self, enabled: bool, total: int, desc: str, unit: str = "step"):
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm
            self.bar = tqdm(total=total, unit=unit, desc=desc)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()

    def update(self, n):
        if self.bar is not None:
            self.bar.update(n)

    def set_postfix(self, **kw):
        if self.bar is not None:
            self.bar.set_postfix(**kw)


def cache_key(cfg: dict, tables, extra=None) -> str:
    """12 hex digits of the SHA-256 of the config tables ``tables`` (and ``extra``): the name
    of a cached texture, the same for every run of a campaign that shares those tables."""
    keys = {t: cfg[t] for t in tables}
    if extra:
        keys["extra"] = extra
    return hashlib.sha256(json.dumps(keys, sort_keys=True).encode()).hexdigest()[:12]


def load_texture(path):
    """The texture cached at ``path`` (dict of arrays, 0-d ones as Python scalars), or None when
    ``path`` is None or absent."""
    if path is None or not os.path.exists(path):
        return None
    import numpy as np
    d = np.load(path)
    return {k: (d[k] if d[k].ndim else d[k].item()) for k in d.files}


def save_texture(path, tex: dict) -> None:
    """Write ``tex`` to ``path`` atomically (a killed run leaves no partial cache); nothing
    when ``path`` is None."""
    if path is None:
        return
    import numpy as np
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez(tmp, **tex)
    os.replace(tmp, path)


def _unknown(name, accepted):
    close = difflib.get_close_matches(name.rsplit(".", 1)[-1], accepted, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ConfigError(f"unknown key {name!r}{hint}; accepted: {', '.join(sorted(accepted))}")


def validate(raw: dict, schema: dict, scene: str) -> dict:
    """Tables of validated values with defaults filled in (plus ``scene`` and, when given,
    ``campaign``: key -> list of values, each value checked against its key)."""
    raw = dict(raw)
    raw.pop("scene", None)
    campaign = raw.pop("campaign", None)
    out = {"scene": scene}
    for table in raw:
        if table not in schema:
            raise _unknown(table, list(schema) + ["campaign"])
        if not isinstance(raw[table], dict):
            raise ConfigError(f"{table}: expected a table [{table}], got {raw[table]!r}")
    for table, keys in schema.items():
        given = dict(raw.get(table, {}))
        vals = {}
        for k in given:
            if k not in keys:
                raise _unknown(f"{table}.{k}", keys)
        for k, key in keys.items():
            name = f"{table}.{k}"
            if k in given:
                vals[k] = key.check(name, given[k])
            elif key.default is REQUIRED:
                raise ConfigError(f"{name}: missing; expected {key.describe()}")
            else:
                vals[k] = key.default
        out[table] = vals
    if isinstance(campaign, dict) and "jobs" in campaign:
        campaign = dict(campaign)
        jobs = campaign.pop("jobs")
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ConfigError(f"campaign.jobs: expected an integer >= 1 (worker processes "
                              f"running the campaign's runs at once), got {jobs!r}")
        out["jobs"] = jobs
        campaign = campaign or None
    if campaign is not None:
        if not isinstance(campaign, dict) or not campaign:
            raise ConfigError("campaign: expected a table of 'table.key = [values, ...]'")
        camp = {}
        for name, values in _flatten(campaign).items():
            table, _, k = name.partition(".")
            if table not in schema or k not in schema[table]:
                raise _unknown(name, [f"{t}.{q}" for t in schema for q in schema[t]])
            if not isinstance(values, list) or not values:
                raise ConfigError(f"campaign.{name}: expected a non-empty list of values, "
                                  f"got {values!r}")
            camp[name] = [schema[table][k].check(f"campaign.{name}", v) for v in values]
        out["campaign"] = camp
    return out


def _flatten(d, prefix=""):
    """{'a': {'b': 1}} -> {'a.b': 1} (campaign keys may be written either way)."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """``'table.key=value'`` -> ('table.key', value); the value is read as TOML (numbers,
    booleans, lists, quoted strings) or taken as a bare string."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or "." not in name:
        raise ConfigError(f"--set expects table.key=value, got {text!r}")
    try:
        v = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        v = value.strip()
    return name, v


def apply_overrides(raw: dict, overrides) -> dict:
    raw = json.loads(json.dumps(raw))  # a deep copy of plain TOML data
    for item in overrides:
        name, v = parse_override(item) if isinstance(item, str) else item
        *tables, k = name.split(".")
        d = raw
        for t in tables:
            d = d.setdefault(t, {})
            if not isinstance(d, dict):
                raise ConfigError(f"--set {name}: {t!r} is not a table")
        d[k] = v
    return raw


def scene_module(name: str):
    """The module of a scene (it must define SCHEMA and run_config)."""
    from .scenes import CONFIG_SCENES
    if name not in CONFIG_SCENES:
        raise ConfigError(f"scene: unknown scene {name!r}; accepted: {', '.join(CONFIG_SCENES)}")
    return importlib.import_module(f"dem_jax.scenes.{name}")


def read(path) -> dict:
    """Raw TOML of a scene file; ``path`` may name a shipped config (see :func:`shipped`)."""
    if not os.path.exists(path) and os.path.exists(os.path.join(configs_dir(), str(path))):
        path = os.path.join(configs_dir(), str(path))
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"scene file {str(path)!r} not found; shipped configs: "
                          f"{', '.join(shipped())}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def load(path, overrides=()) -> dict:
    """Read, override and validate a scene file; returns the validated config."""
    raw = apply_overrides(read(path), overrides)
    scene = raw.get("scene")
    if not isinstance(scene, str):
        raise ConfigError(f"{path}: the file must name its scene (scene = \"...\")")
    return validate(raw, scene_module(scene).SCHEMA, scene)


def configs_dir() -> str:
    return os.path.join(os.path.dirname(__file__), "scenes", "configs")


def shipped() -> list[str]:
    """File names of the scene files shipped with the package."""
    d = configs_dir()
    return sorted(f for f in os.listdir(d) if f.endswith(".toml")) if os.path.isdir(d) else []


def runs(cfg: dict) -> list[tuple[str, dict]]:
    """(folder name, config) of each run of a campaign (one run without a campaign)."""
    camp = cfg.get("campaign")
    base = {k: v for k, v in cfg.items() if k not in ("campaign", "jobs")}
    if not camp:
        return [("", base)]
    names = list(camp)
    out = []
    for combo in itertools.product(*(camp[n] for n in names)):
        c = json.loads(json.dumps(base))
        for n, v in zip(names, combo):
            t, k = n.split(".")
            c[t][k] = v
        label = "_".join(f"{n.split('.')[1]}={v:g}" if isinstance(v, (int, float))
                         else f"{n.split('.')[1]}={v}" for n, v in zip(names, combo))
        out.append((label, c))
    return out


def cpu_count() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _minutes(s: float) -> str:
    return f"{s / 60:.1f} min" if s < 5400 else f"{s / 3600:.2f} h"


def _write_result(d: str, label: str, res: dict) -> dict:
    """``d/result.json`` written atomically (a temporary file renamed over it): the file exists
    only for a finished run, whatever interrupted the campaign."""
    res = dict(_plain(res), run=label)
    done = os.path.join(d, "result.json")
    tmp = done + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(res, f, indent=1)
    os.replace(tmp, done)
    return res


def _worker(conn, threads: int) -> None:
    """A worker process (spawned: no JAX state is inherited) running runs one after the other
    as the parent sends them, so that its compiled functions serve all its runs: the native
    engine's threads from ``DEM_JAX_THREADS`` (set to ``threads`` unless the caller set it),
    no progress bars, each result written atomically by :func:`_write_result`; it answers
    ("done", label) or ("error", label, message) per run, and stops on None."""
    import signal
    import traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent terminates the workers
    if threads and not os.environ.get("DEM_JAX_THREADS"):
        os.environ["DEM_JAX_THREADS"] = str(threads)
    while True:
        task = conn.recv()
        if task is None:
            return
        modname, c, d, label = task
        try:
            mod = importlib.import_module(modname)
            _write_result(d, label, mod.run_config(c, d, progress=False))
        except Exception as e:  # noqa: BLE001 (reported to the parent, which stops)
            traceback.print_exc()
            conn.send(("error", label, f"{type(e).__name__}: {e}"))
        else:
            conn.send(("done", label))


def _prepare_shared(mod, pending, out, progress):
    """Make every pending run's cached texture (and the native kernel) before the workers
    start, in this process, so that no two workers prepare the same cache entry (a texture
    shared by the whole campaign is made once; the others load it). Scenes without
    ``prepare_texture`` have nothing shared."""
    if mod.__name__.startswith("dem_jax."):  # the native kernel: built here, not by each
        from . import native                   # worker at once
        try:
            native.build()
        except native.NativeUnavailable:
            pass  # the workers fall back to the JAX engine ('auto') or report it
    prep = getattr(mod, "prepare_texture", None)
    if prep is None:
        return
    for _, _, c, d in pending:
        prep(c, cache_dir=os.path.dirname(os.path.abspath(d)),
             progress=progress and c.get("output", {}).get("progress", True))


def _run_parallel(mod, pending, out, jobs, threads, progress, n_total, n_done):
    """Run ``pending`` (k, label, config, folder) in ``jobs`` spawned worker processes
    (:func:`_worker`, each running one run at a time); prints one line per finished run with
    the campaign's ETA. Ctrl-C (or any error here) terminates the workers: a run without its
    ``result.json`` is run again on resume. A failed run or a killed worker stops the
    scheduling of new runs; the running ones finish, then a RuntimeError names the failed
    runs."""
    import multiprocessing as mp
    import time
    from multiprocessing.connection import wait
    ctx = mp.get_context("spawn")
    queue = list(pending)
    workers = []  # [process, connection]
    busy = {}  # worker index -> (k, label, folder, start time)
    walls, failed = [], []
    t0 = time.perf_counter()
    try:
        for _ in range(jobs):
            a, b = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(b, threads), name="dem-jax run worker")
            p.start()
            b.close()
            workers.append([p, a])
        idle = list(range(jobs))
        while queue or busy:
            while queue and idle and not failed:
                w = idle.pop(0)
                k, label, c, d = queue.pop(0)
                os.makedirs(d, exist_ok=True)
                workers[w][1].send((mod.__name__, c, d, label))
                busy[w] = (k, label, d, time.perf_counter())
            if not busy:
                break
            ready = wait([workers[w][1] for w in busy] + [workers[w][0].sentinel for w in busy])
            for w in list(busy):
                p, conn = workers[w]
                if conn not in ready and p.sentinel not in ready:
                    continue
                k, label, d, ts = busy.pop(w)
                try:
                    msg = conn.recv() if conn.poll() else ("died",)
                except (EOFError, OSError):
                    msg = ("died",)
                now = time.perf_counter()
                if msg[0] != "done" or not os.path.exists(os.path.join(d, "result.json")):
                    if msg[0] == "error":
                        why = msg[2]
                    else:
                        p.join(5)
                        why = f"worker exit code {p.exitcode}"
                    failed.append(label)
                    print(f"[{k + 1}/{n_total}] {label}: FAILED ({why}); no result written",
                          flush=True)
                    if msg[0] == "error":
                        idle.append(w)
                    continue
                idle.append(w)
                walls.append(now - ts)
                n_done += 1
                if progress:
                    mean = sum(walls) / len(walls)
                    left = sum(max(mean - (now - r[3]), 0.0) for r in busy.values())
                    eta = (left + mean * len(queue)) / jobs
                    print(f"[{k + 1}/{n_total}] {label}: done in {_minutes(now - ts)}; "
                          f"{n_done}/{n_total} done, campaign {_minutes(now - t0)} so far, "
                          f"ETA {_minutes(eta)}", flush=True)
        for p, conn in workers:  # no more runs: the workers stop
            if p.is_alive():
                try:
                    conn.send(None)
                except OSError:
                    pass
        for p, _ in workers:
            p.join(30)
    finally:
        for p, _ in workers:  # Ctrl-C or an error here: no orphan workers
            if p.is_alive():
                p.terminate()
        for p, _ in workers:
            p.join()
    if failed:
        raise RuntimeError(f"{len(failed)} run(s) failed: {', '.join(failed)} (see the "
                           f"workers' messages above); the finished runs are kept, run the "
                           f"campaign again to resume")


def run(path, out=None, overrides=(), progress=True, jobs=None) -> list[dict]:
    """Run a scene file (or each run of its campaign) into ``out`` (default
    ``out/<file stem>``); returns the results in campaign order. Finished runs are skipped
    (resume). ``jobs`` (default ``campaign.jobs``, else 1): worker processes running the
    campaign's independent runs at once, each with ``DEM_JAX_THREADS`` = cores // jobs unless
    that variable is set; the cached textures are made first, in this process; the summary
    (e.g. the yield loci) is made once all runs have finished."""
    import time
    cfg = load(path, overrides)
    mod = scene_module(cfg["scene"])
    if jobs is None:
        jobs = cfg.get("jobs", 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs: expected an integer >= 1, got {jobs!r}")
    out = out or os.path.join("out", os.path.splitext(os.path.basename(str(path)))[0])
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(cfg, f, indent=1)
    todo = runs(cfg)
    pending = []
    for k, (label, c) in enumerate(todo):
        d = os.path.join(out, label) if label else out
        if os.path.exists(os.path.join(d, "result.json")):
            if progress:
                print(f"[{k + 1}/{len(todo)}] {label or cfg['scene']}: done earlier, skipped")
        else:
            pending.append((k, label, c, d))
    n_done = len(todo) - len(pending)
    jobs = min(jobs, len(pending)) or 1
    if jobs > 1:
        threads = max(1, cpu_count() // jobs)
        if progress:
            print(f"{len(pending)} runs in {jobs} worker processes "
                  f"(DEM_JAX_THREADS={os.environ.get('DEM_JAX_THREADS') or threads})",
                  flush=True)
        _prepare_shared(mod, pending, out, progress)
        _run_parallel(mod, pending, out, jobs, threads, progress, len(todo), n_done)
    else:
        t0 = time.perf_counter()
        for i, (k, label, c, d) in enumerate(pending):
            os.makedirs(d, exist_ok=True)
            if progress and label:
                print(f"[{k + 1}/{len(todo)}] {label}", flush=True)
            ts = time.perf_counter()
            _write_result(d, label, mod.run_config(c, d, progress=progress))
            if progress and label:
                now = time.perf_counter()
                eta = (now - t0) / (i + 1) * (len(pending) - i - 1)
                print(f"[{k + 1}/{len(todo)}] {label}: done in {_minutes(now - ts)}; "
                      f"{n_done + i + 1}/{len(todo)} done, ETA {_minutes(eta)}", flush=True)
    results = []
    for label, _ in todo:
        with open(os.path.join(os.path.join(out, label) if label else out, "result.json")) as f:
            results.append(json.load(f))
    if len(todo) > 1 and hasattr(mod, "summarize"):  # e.g. the yield loci of a campaign
        mod.summarize(cfg, results, out)
    return results


def _plain(d):
    """JSON-ready copy: numpy scalars to floats, arrays to lists, other objects dropped."""
    import numpy as np
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        elif isinstance(v, np.generic):
            out[k] = v.item()
        elif isinstance(v, (np.ndarray, list, tuple)):
            try:
                out[k] = np.asarray(v, float).tolist()
            except (TypeError, ValueError):
                continue
        elif isinstance(v, dict):
            out[k] = _plain(v)
    return out


def run_cli(args) -> int:
    """``dem-jax run CONFIG.toml [--out DIR] [--set key=value ...] [--jobs N]``."""
    import sys
    if args.list:
        for name in shipped():
            with open(os.path.join(configs_dir(), name)) as f:
                first = f.readline().lstrip("# ").strip()
            print(f"{name:32s} {first}")
        return 0
    if not args.config:
        print("dem-jax run: give a scene file (or --list)", file=sys.stderr)
        return 2
    try:
        results = run(args.config, out=args.out, overrides=args.overrides,
                      progress=not args.no_progress, jobs=getattr(args, "jobs", None))
    except ConfigError as e:
        print(f"dem-jax run: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # a failed worker of a parallel campaign
        print(f"dem-jax run: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dem-jax run: interrupted; the finished runs are kept (result.json), run the "
              "same command again to resume", file=sys.stderr)
        return 130
    from .cli import fmt
    for r in results:
        keys = [k for k in ("run", "sigma", "w", "tau_steady", "Z_L", "inertial_number",
                            "wall_s") if k in r]
        print("  ".join(f"{k}={fmt(r[k]) if not isinstance(r[k], str) else r[k]}"
                        for k in keys))
    return 0
