"""`rig sweep SPEC.toml`: many rig runs over a design of config values, one table.

A spec names axes (the `rig run` flags such as mode, experiment and seed, or any dotted
config key) and a design (grid: the cartesian product of the axes; random: n points drawn
with a seed). Every point is resolved to its full config and validated before anything
runs, and is named by a hash of that config, so a re-run skips the points already done
and a changed spec runs only the points that changed. Points run in local worker
processes, or on a Dask cluster; a failing point becomes a "failed" row, not a crash.
docs/sweep.md is the user's description of all this.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import random
import signal
import subprocess
import sys
import tomllib
import traceback
import types
import uuid
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.config import (
    CONFIG_DIR,
    ConfigError,
    RigConfig,
    parse_toml,
    read_text_bounded,
    run_config,
)

# Axes named like the `rig run` flags that set one key (rig/cli.py run_config).
FLAG_KEYS: dict[str, str] = {
    "control": "servo.control", "zeta": "plant.wall.zeta_m", "speed": "task.speed",
    "force": "task.force_N", "force_rate": "force_dsp.rate_hz", "cycles": "task.cycles",
    "seed": "run.seed", "clock": "run.clock",
}
# Axes that choose a config file layer, as --experiment and --mode do.
LAYER_AXES = ("experiment", "mode")
DESIGNS = ("grid", "random")
# The most points one spec may expand to (each is a config held in memory and a run).
MAX_POINTS = 100_000
# How an axis may be written besides a plain list of values, per design.
GENERATORS = {"grid": ("values", "integers", "linspace"),
              "random": ("choices", "integers", "uniform", "loguniform")}
_ALL_GENERATORS = frozenset(GENERATORS["grid"] + GENERATORS["random"])
# summary.json keys that measure this machine, not the rig: they differ from run to run,
# so they go to timing.csv and stay out of results.csv (which must compare equal).
MACHINE_KEYS = ("wall_time_s", "startup_s", "realtime_factor", "peak_rss_mb", "pss_mb",
                "rig_pss_mb")


@dataclass(frozen=True)
class Point:
    """One rig run of the sweep: its axis values, its resolved config and its id."""

    index: int  # place in the design (spec order), from 0
    axes: dict[str, Any]
    cfg: RigConfig
    id: str

    def describe(self) -> str:
        """The axis values in words, for messages."""
        return ", ".join(f"{k}={_show(v)}" for k, v in self.axes.items()) or "the base point"


@dataclass
class Spec:
    """A validated sweep spec and its points (distinct by id, in spec order)."""

    path: Path
    design: str
    axis_names: list[str]
    points: list[Point]
    duplicates: int = 0  # design points whose config another point already has
    text: bytes = b""


@dataclass
class Outcome:
    """What one sweep invocation did."""

    ran: list[str] = field(default_factory=list)  # ids run now (done or failed)
    skipped: list[str] = field(default_factory=list)  # ids already done before
    failed: dict[str, str] = field(default_factory=dict)  # id -> one-line error, this run


def _show(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


def _toml_value(v: Any) -> str:
    """A value as TOML for a key=value override (JSON scalars and lists are TOML)."""
    return json.dumps(v)


# --- the spec ---------------------------------------------------------------------------

def _flatten_keys(table: dict, where: str, is_leaf: Callable[[Any], bool],
                  prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables to dotted names: `plant.wall.zeta_m = ...` written bare or
    quoted means the same key."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not is_leaf(v):
            out.update(_flatten_keys(v, where, is_leaf, f"{name}."))
        else:
            if name in out:
                raise ConfigError(f"{where}.{name}: given twice")
            out[name] = v
    return out


def _is_generator(v: Any) -> bool:
    return isinstance(v, dict) and bool(v) and set(v) <= _ALL_GENERATORS


def _check_name(where: str, name: str) -> None:
    if "." in name or name in FLAG_KEYS or name in LAYER_AXES:
        return
    valid = ", ".join((*LAYER_AXES, *FLAG_KEYS))
    raise ConfigError(f"{where}.{name}: unknown axis; valid: {valid}, or a dotted config "
                      "key such as plant.wall.zeta_m")


def _number(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: expected a number, got {v!r}")
    return v


def _integer(where: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{where}: expected an integer, got {v!r}")
    return v


def _pair(where: str, v: Any, kind: Callable[[str, Any], Any]) -> tuple[Any, Any]:
    if not isinstance(v, list) or len(v) != 2:
        raise ConfigError(f"{where}: expected [low, high], got {v!r}")
    lo, hi = kind(where, v[0]), kind(where, v[1])
    if lo > hi:
        raise ConfigError(f"{where}: low {lo} is above high {hi}")
    return lo, hi


def _grid_values(where: str, v: Any) -> list[Any]:
    """An axis of a grid: a list, {values}, {integers = [lo, hi]} (every integer, both
    ends included) or {linspace = [lo, hi, n]}."""
    if isinstance(v, list):
        values = v
    elif _is_generator(v) and len(v) == 1:
        (gen, arg), = v.items()
        w = f"{where}.{gen}"
        if gen not in GENERATORS["grid"]:
            raise ConfigError(f"{w}: not a grid axis (a grid takes a list, values, integers "
                              "or linspace; uniform and loguniform are for random designs)")
        if gen == "values":
            values = arg if isinstance(arg, list) else [arg]
        elif gen == "integers":
            lo, hi = _pair(w, arg, _integer)
            if hi - lo + 1 > MAX_POINTS:
                raise ConfigError(f"{w}: {hi - lo + 1} values; an axis has at most "
                                  f"{MAX_POINTS}")
            values = list(range(lo, hi + 1))
        else:
            if not isinstance(arg, list) or len(arg) != 3:
                raise ConfigError(f"{w}: expected [low, high, count], got {arg!r}")
            lo, hi = _number(w, arg[0]), _number(w, arg[1])
            n = _integer(w, arg[2])
            if not 1 <= n <= MAX_POINTS:
                raise ConfigError(f"{w}: count must be 1..{MAX_POINTS}, got {n}")
            values = [lo] if n == 1 else [lo + (hi - lo) * i / (n - 1) for i in range(n - 1)]
            if n > 1:
                values.append(hi)
    else:
        raise ConfigError(f"{where}: expected a list of values or one of "
                          f"{', '.join(GENERATORS['grid'])}, got {v!r}")
    if not values:
        raise ConfigError(f"{where}: no values")
    return values


def _random_axis(where: str, v: Any) -> Callable[[random.Random], Any]:
    """An axis of a random design: a list or {choices} (one drawn uniformly),
    {integers = [lo, hi]} (both ends included), {uniform = [lo, hi]} or
    {loguniform = [lo, hi]} (lo > 0)."""
    if isinstance(v, list) or (_is_generator(v) and set(v) == {"choices"}):
        choices = v if isinstance(v, list) else v["choices"]
        if not isinstance(choices, list) or not choices:
            raise ConfigError(f"{where}: no values to choose from")
        return lambda rng: choices[rng.randrange(len(choices))]
    if not (_is_generator(v) and len(v) == 1):
        raise ConfigError(f"{where}: expected a list of choices or one of "
                          f"{', '.join(GENERATORS['random'])}, got {v!r}")
    (gen, arg), = v.items()
    w = f"{where}.{gen}"
    if gen not in GENERATORS["random"]:
        raise ConfigError(f"{w}: not a random axis (a random design takes a list, choices, "
                          "integers, uniform or loguniform)")
    if gen == "integers":
        ilo, ihi = _pair(w, arg, _integer)
        return lambda rng: rng.randint(ilo, ihi)
    lo, hi = _pair(w, arg, _number)
    if gen == "uniform":
        return lambda rng: rng.uniform(lo, hi)
    if lo <= 0:
        raise ConfigError(f"{w}: low must be > 0, got {lo}")
    return lambda rng: math.exp(rng.uniform(math.log(lo), math.log(hi)))


def design_points(path: Path, design: str, axes: dict[str, Any], n: int | None = None,
                  seed: int | None = None) -> list[dict[str, Any]]:
    """Every design point's axis values, in spec order: a grid's cartesian product (the
    last axis varying fastest), or n random draws (each point draws its axes in spec
    order from one random.Random(seed), so the same spec gives the same points)."""
    names = list(axes)
    if design == "grid":
        columns = [_grid_values(f"{path}: axes.{k}", axes[k]) for k in names]
        if math.prod(len(c) for c in columns) > MAX_POINTS:
            raise ConfigError(f"{path}: the grid has {math.prod(len(c) for c in columns)} "
                              f"points; at most {MAX_POINTS} (split the sweep)")
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*columns)]
    draws = [_random_axis(f"{path}: axes.{k}", axes[k]) for k in names]
    rng = random.Random(seed)
    return [{k: draw(rng) for k, draw in zip(names, draws, strict=True)}
            for _ in range(n or 0)]


def modes() -> list[int]:
    """The integration modes there are files for in config/modes."""
    return sorted(int(p.stem[4:]) for p in (CONFIG_DIR / "modes").glob("mode*.toml")
                  if p.stem[4:].isdigit())


def point_config(values: dict[str, Any], files: Iterable[Path] = ()) -> RigConfig:
    """The resolved config of one point, layered as `rig run` layers its flags
    (shared.config.run_config): defaults < experiment < mode < the spec's config files <
    flag-named values < dotted keys."""
    sets = [f"{FLAG_KEYS[k]}={_toml_value(v)}" for k, v in values.items() if k in FLAG_KEYS]
    sets += [f"{k}={_toml_value(v)}" for k, v in values.items() if "." in k]
    return run_config(values.get("experiment"), values.get("mode"), files, overrides=sets)


def point_id(cfg: RigConfig) -> str:
    """A stable name for a resolved config: the same config always gets the same id, and
    any change to any key gives another."""
    text = json.dumps(cfg.model_dump(), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def load_spec(path: str | Path) -> Spec:
    """Read, validate and expand a sweep spec; every point's config is resolved (and so
    checked against the schema) here, before anything runs."""
    path = Path(path)
    try:
        text = read_text_bounded(path, "sweep spec").encode()
        raw = parse_toml(text.decode(), str(path))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such sweep spec") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: TOML syntax error: {e}") from None
    for section in raw:
        if section not in ("sweep", "base", "axes"):
            raise ConfigError(f"{path}: {section}: unknown section; valid: sweep, base, axes")
    for section in raw.values():
        if not isinstance(section, dict):
            raise ConfigError(f"{path}: sweep, base and axes must be tables")
    head = raw.get("sweep", {})
    for k in head:
        if k not in ("design", "points", "seed"):
            raise ConfigError(f"{path}: sweep.{k}: unknown key; valid: design, points, seed")
    design = head.get("design", "grid")
    if design not in DESIGNS:
        raise ConfigError(f"{path}: sweep.design: {design!r} is not one of grid, random")
    n = seed = None
    if design == "random":
        for k in ("points", "seed"):
            if k not in head:
                raise ConfigError(f"{path}: sweep.{k}: a random design needs it")
        n = _integer(f"{path}: sweep.points", head["points"])
        seed = _integer(f"{path}: sweep.seed", head["seed"])
        if n < 1 or seed < 0:
            raise ConfigError(f"{path}: sweep.points must be >= 1 and sweep.seed >= 0")
        if n > MAX_POINTS:
            raise ConfigError(f"{path}: sweep.points: at most {MAX_POINTS}, got {n}")
    else:
        for k in ("points", "seed"):
            if k in head:
                raise ConfigError(f"{path}: sweep.{k}: only a random design takes it")

    base = _flatten_keys(raw.get("base", {}), f"{path}: base", lambda _v: False)
    files_raw = base.pop("config", [])
    if isinstance(files_raw, str):
        files_raw = [files_raw]
    if not isinstance(files_raw, list) or not all(isinstance(f, str) for f in files_raw):
        raise ConfigError(f"{path}: base.config: expected a list of TOML file names")
    files = [(path.parent / f) for f in files_raw]
    for f in files:
        if not f.is_file():
            raise ConfigError(f"{f}: no such config file (base.config of {path})")
    axes = _flatten_keys(raw.get("axes", {}), f"{path}: axes", _is_generator)
    for name in base:
        _check_name(f"{path}: base", name)
    for name in axes:
        if name == "config":
            raise ConfigError(f"{path}: axes.config: config files are a [base] setting")
        _check_name(f"{path}: axes", name)
        if name in base:
            raise ConfigError(f"{path}: axes.{name}: also set in [base]; keep it in one")

    points: list[Point] = []
    seen: set[str] = set()
    duplicates = 0
    for i, values in enumerate(design_points(path, design, axes, n, seed)):
        try:
            cfg = point_config({**base, **values}, files)
        except ConfigError as e:
            msg = str(e).removeprefix("--set ")  # the key follows
            where = ", ".join(f"{k}={_show(v)}" for k, v in values.items())
            raise ConfigError(f"{path}: point {i} ({where}): {msg}") from None
        pid = point_id(cfg)
        if pid in seen:
            duplicates += 1
            continue
        seen.add(pid)
        points.append(Point(i, values, cfg, pid))
    return Spec(path, design, list(axes), points, duplicates, text)


# --- running one point ------------------------------------------------------------------

def _one_line(e: BaseException, limit: int = 300) -> str:
    """An exception as one line of at most `limit` characters, its kind first."""
    text = " ".join(str(e).split()) or "(no message)"
    line = f"{type(e).__name__}: {text}"
    return line if len(line) <= limit else line[: limit - 3] + "..."


def run_point(cfg: RigConfig, log_dir: str | None = None) -> dict:
    """Run one point in this process and return its record: {"status": "done",
    "summary": ...} or {"status": "failed", "error": one line, "detail": traceback}.
    Never raises for a failing run, so one bad point cannot stop the others."""
    try:
        from rig.inline import run_inline
        from rig.launcher import run_processes
        from rig.summary import summarize

        out = None
        if log_dir is not None:
            out = Path(log_dir)
            out.mkdir(parents=True, exist_ok=True)
        runner = run_inline if cfg.run.clock == "inline" else run_processes
        messages, facts = runner(cfg, out)
        return {"status": "done", "summary": summarize(cfg, messages, facts)}
    except Exception as e:  # noqa: BLE001 - a failed point is data, reported in its row
        return {"status": "failed", "error": _one_line(e), "detail": traceback.format_exc()}


def cluster_point(cfg: RigConfig, log_dir: str | None = None) -> dict:
    """run_point as a Dask task. An inline point runs in the worker itself; a virtual or
    wall point forks four processes, which a Dask worker (a daemon process with threads
    of its own) must not do, so it runs in a fresh interpreter started for it."""
    if cfg.run.clock == "inline":
        return run_point(cfg, log_dir)
    root = str(Path(__file__).resolve().parents[1])  # the same code as this worker's
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    r = subprocess.run([sys.executable, "-m", "rig.sweep"], cwd=root, env=env, text=True,
                       input=json.dumps({"cfg": cfg.model_dump(), "log_dir": log_dir}),
                       capture_output=True, check=False)
    try:
        return json.loads(r.stdout)
    except json.JSONDecodeError:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        return {"status": "failed", "error": f"point process exited {r.returncode}: {tail}",
                "detail": r.stderr}


def _died(e: BaseException) -> dict:
    return {"status": "failed", "error": f"its worker process died ({_one_line(e)})",
            "detail": "".join(traceback.format_exception(e))}


# --- local and cluster execution --------------------------------------------------------

OnResult = Callable[[Point, dict], None]
PointFn = Callable[[dict, str | None], dict]


def local_workers() -> int:
    """The cores this process may run on (the default local pool size)."""
    return len(os.sched_getaffinity(0))


def _quiet_worker() -> None:
    """Pool initializer: an idle worker ignores Ctrl-C (the sweep process handles it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _in_worker(fn: PointFn, cfg: RigConfig, log_dir: str | None) -> dict:
    """Run one point in a pool worker; Ctrl-C reaches the run (a virtual run's launcher
    then stops its processes in order) only while one is running."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return fn(cfg, log_dir)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(points: list[Point], workers: int, log_dirs: dict[str, str | None],
              on_result: OnResult, fn: PointFn = run_point) -> None:
    """Run points in a pool of forked worker processes, each running one point at a time
    (a rig run forks its own processes: never two in one process at once). Workers are
    reused: a fresh interpreter per point would spend more on start-up than an inline
    run takes. At most `workers` points are in flight, so when a worker dies (the pool
    breaks) the suspects are known: each is retried alone, and one that kills its worker
    again fails with that error while the rest go on."""
    ctx = mp.get_context("fork")
    queue = deque(points)
    suspects: list[Point] = []
    while queue or suspects:
        if suspects:
            p = suspects.pop(0)
            with ProcessPoolExecutor(1, mp_context=ctx, initializer=_quiet_worker) as solo:
                try:
                    res = solo.submit(_in_worker, fn, p.cfg, log_dirs.get(p.id)).result()
                except BrokenProcessPool as e:
                    res = _died(e)
            on_result(p, res)
            continue
        pool = ProcessPoolExecutor(min(workers, len(queue)), mp_context=ctx,
                                   initializer=_quiet_worker)
        inflight: dict[Future, Point] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < workers:
                    p = queue.popleft()
                    inflight[pool.submit(_in_worker, fn, p.cfg, log_dirs.get(p.id))] = p
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                broken = False
                for fut in sorted(done, key=lambda f: inflight[f].index):
                    p = inflight.pop(fut)
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        suspects.append(p)
                        broken = True
                        continue
                    on_result(p, res)
                if broken:
                    suspects.extend(inflight.pop(f) for f in list(inflight)
                                    if not f.done() or f.exception() is not None)
                    break
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            # interrupted: keep what the points in flight still finished
            for fut, p in sorted(inflight.items(), key=lambda item: item[1].index):
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    on_result(p, fut.result())


CLUSTER_EXTRA = "python3 -m pip install -e '.[cluster]'"


def require_cluster() -> None:
    """Refuse --scheduler in one line when dask.distributed is not installed: it comes
    with the `cluster` extra only, since local sweeps never use it."""
    try:
        import distributed  # noqa: F401
    except ImportError as e:
        raise ConfigError(f"--scheduler needs the cluster extra (dask, distributed): {e}; "
                          f"install it with {CLUSTER_EXTRA}") from None


def connect(scheduler: str, timeout_s: float = 10.0) -> Any:
    """A dask.distributed Client of the scheduler, or a ConfigError (a user's address)."""
    require_cluster()
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise ConfigError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: "
                          f"{_one_line(e)}") from None


def run_cluster(points: list[Point], client: Any, log_dirs: dict[str, str | None],
                on_result: OnResult) -> None:
    """Run points as tasks on a Dask cluster through `client`. Each task gets its
    point's resolved config, so the workers need this package at the same version but
    not the spec or its files; they send back the summary, and this process writes it.
    Tasks still pending on the way out (Ctrl-C) are cancelled."""
    from distributed import KilledWorker, as_completed

    token = uuid.uuid4().hex[:8]
    futures: dict = {}
    try:
        futures = {client.submit(cluster_point, p.cfg, log_dirs.get(p.id),
                                 key=f"rig-point-{p.id}-{token}", pure=False): p
                   for p in points}
        for fut in as_completed(futures, loop=client.loop):
            p = futures[fut]
            try:
                res = fut.result()
            except KilledWorker as e:
                res = _died(e)
            except Exception as e:  # noqa: BLE001 - e.g. a worker without this package
                res = {"status": "failed", "error": f"the cluster could not run it: "
                       f"{_one_line(e)}", "detail": "".join(traceback.format_exception(e))}
            on_result(p, res)
    finally:
        if futures:
            client.cancel(list(futures))


# --- the output folder ------------------------------------------------------------------

def point_dir(out: Path, pid: str) -> Path:
    """Where one point's files live."""
    return out / "points" / pid


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # a killed sweep never leaves a half file that counts as done


def is_done(out: Path, pid: str) -> bool:
    """A point is done once its summary.json exists (failed points are run again)."""
    return (point_dir(out, pid) / "summary.json").is_file()


def record_result(out: Path, p: Point, res: dict) -> None:
    """Keep one point's result: its summary.json, or error.txt for a failure."""
    d = point_dir(out, p.id)
    d.mkdir(parents=True, exist_ok=True)
    if res["status"] == "done":
        _write_atomic(d / "summary.json", json.dumps(res["summary"], indent=2) + "\n")
        (d / "error.txt").unlink(missing_ok=True)
    else:
        _write_atomic(d / "error.txt", res["error"] + "\n\n" + res.get("detail", "") + "\n")


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    """summary.json as table cells: small dicts dotted (sample_delay_s.p50), short lists
    indexed (beta_hat_final[0]), the fault codes joined by spaces."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if name == "faults" and isinstance(v, list):
            out[name] = " ".join(str(f.get("code", f)) if isinstance(f, dict) else str(f)
                                 for f in v)
        elif isinstance(v, dict):
            out.update(_flat(v, f"{name}."))
        elif isinstance(v, list) and all(not isinstance(x, (dict, list)) for x in v):
            out.update({f"{name}[{i}]": x for i, x in enumerate(v)})
        elif isinstance(v, (list, dict)):
            out[name] = json.dumps(v)
        else:
            out[name] = v
    return out


def _identity(cfg: RigConfig) -> dict[str, Any]:
    """The columns a failed point still gets, from its config (summary.json's first keys)."""
    return {"experiment": cfg.run.experiment, "mode": cfg.mode.number,
            "control": cfg.servo.control, "clock": cfg.run.clock,
            "zeta_m": cfg.plant.wall.zeta_m, "seed": cfg.run.seed}


def _machine(name: str) -> bool:
    return any(name == k or name.startswith(f"{k}.") for k in MACHINE_KEYS)


def table(spec: Spec, out: Path) -> tuple[list[dict], list[dict]]:
    """The results and timing rows of every point of the spec, in spec order, read from
    the output folder (so a table never depends on which run or worker made a point)."""
    results, timing = [], []
    for p in spec.points:
        d = point_dir(out, p.id)
        row: dict[str, Any] = {"point": p.id}
        row.update({k: (json.dumps(v) if isinstance(v, list) else v)
                    for k, v in p.axes.items()})
        cells: dict[str, Any]
        if (d / "summary.json").is_file():
            cells = _flat(json.loads((d / "summary.json").read_text()))
            row.update(status="done", error="")
        else:
            cells = _identity(p.cfg)
            error = ""
            if (d / "error.txt").is_file():
                error = (d / "error.txt").read_text().splitlines()[0]
            row.update(status="failed" if error else "not run", error=error)
        row.update({k: v for k, v in cells.items() if k not in row and not _machine(k)})
        results.append(row)
        timing.append({"point": p.id, "status": row["status"],
                       **{k: v for k, v in cells.items() if _machine(k)}})
    return results, timing


def write_csv(rows: list[dict], path: Path) -> None:
    """Rows as CSV; columns in order of first appearance, floats as Python's shortest
    exact repr, so equal results give byte-equal files."""
    import csv

    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(cols), restval="", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    os.replace(tmp, path)


def write_tables(spec: Spec, out: Path) -> list[dict]:
    """results.csv and timing.csv from the folder's points; returns the results rows."""
    results, timing = table(spec, out)
    write_csv(results, out / "results.csv")
    write_csv(timing, out / "timing.csv")
    return results


def pending(spec: Spec, out: Path) -> list[Point]:
    """The points of the spec that `out` has no summary for yet (failed ones included)."""
    return [p for p in spec.points if not is_done(out, p.id)]


def run_sweep(spec: Spec, out: Path, workers: int | None = None,
              scheduler: str | None = None, logs: bool = False,
              progress: Callable[[Point, dict], None] | None = None) -> Outcome:
    """Run every point of the spec not yet done in `out` (locally, or on the Dask
    scheduler given), keep each result as it arrives, then write the tables (also when
    interrupted: the points done so far count on the next run)."""
    todo = pending(spec, out)
    client = connect(scheduler) if todo and scheduler is not None else None
    out.mkdir(parents=True, exist_ok=True)
    _write_atomic(out / "sweep.toml", spec.text.decode())
    todo_ids = {p.id for p in todo}
    outcome = Outcome(skipped=[p.id for p in spec.points if p.id not in todo_ids])
    for p in todo:
        point_dir(out, p.id).mkdir(parents=True, exist_ok=True)
        _write_atomic(point_dir(out, p.id) / "point.json",
                      json.dumps({"axes": p.axes, "config": p.cfg.model_dump()}, indent=2) + "\n")
    log_dirs = {p.id: (str(point_dir(out, p.id).resolve()) if logs else None) for p in todo}

    def on_result(p: Point, res: dict) -> None:
        record_result(out, p, res)
        outcome.ran.append(p.id)
        if res["status"] != "done":
            outcome.failed[p.id] = res["error"]
        if progress is not None:
            progress(p, res)

    try:
        if client is not None:
            run_cluster(todo, client, log_dirs, on_result)
        elif todo:
            run_local(todo, workers or local_workers(), log_dirs, on_result)
    finally:
        if client is not None:
            client.close()
        write_tables(spec, out)
    return outcome


class _CallableModule(types.ModuleType):
    """rig.sweep is this module and the API's rig.sweep(spec) at once: `import rig.sweep`
    makes the module the package's attribute `sweep`, so the module is what calls."""

    def __call__(self, spec: str | Path, out: str | Path | None = None,
                 **kwargs: Any) -> Any:
        from rig.api import sweep

        return sweep(spec, out, **kwargs)


sys.modules[__name__].__class__ = _CallableModule


def _point_main() -> int:
    """`python -m rig.sweep`: run one point given as JSON on stdin ({"cfg", "log_dir"})
    and print its record as JSON (cluster_point's fresh interpreter)."""
    req = json.load(sys.stdin)
    res = run_point(RigConfig.model_validate(req["cfg"]), req.get("log_dir"))
    sys.stdout.write(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(_point_main())

