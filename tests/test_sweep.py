"""`rig sweep`: a small grid locally and on a Dask LocalCluster gives the same table,
re-runs skip what is done, failures are rows, bad specs are one line, random designs
repeat. Every rig run here is inline and cut to a few seconds of rig time."""

from __future__ import annotations

import csv
import os
import shutil
import sys

import pytest

from rig import sweep
from rig.cli import main
from shared.config import layer
from tests.conftest import run_rig

# 2 modes x 2 seeds; 4 s of rig time covers the first touch (about 3.4 s)
GRID = """\
[base]
clock = "inline"
run.duration_s = 4.0
[axes]
mode = [1, 5]
seed = [1, 2]
"""


def _rows(out):
    with (out / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _mtimes(out):
    return {p.parent.name: p.stat().st_mtime_ns for p in out.glob("points/*/summary.json")}


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The grid, run once through the CLI with the local pool."""
    d = tmp_path_factory.mktemp("sweep")
    spec = d / "grid.toml"
    spec.write_text(GRID)
    r = run_rig("sweep", str(spec), "--out", str(d / "local"), timeout=120)
    assert r.returncode == 0, r.stderr
    return spec, d / "local", r


@pytest.mark.slow
def test_grid_runs_every_point_in_spec_order(local):
    spec, out, r = local
    assert "4 points, 4 done, 0 failed; 4 run now" in r.stdout
    rows = _rows(out)
    assert [(row["mode"], row["seed"]) for row in rows] == [("1", "1"), ("1", "2"),
                                                             ("5", "1"), ("5", "2")]
    assert all(row["status"] == "done" and row["clock"] == "inline" for row in rows)
    assert all(float(row["first_contact_s"]) > 3.0 for row in rows)  # the touch is in
    assert "wall_time_s" not in rows[0] and "sample_delay_s.p50" in rows[0]
    assert len({row["point"] for row in rows}) == 4
    for row in rows:
        assert (out / "points" / row["point"] / "summary.json").is_file()
    assert {row["point"] for row in _rows_of(out / "timing.csv")} == \
        {row["point"] for row in rows}


def _rows_of(path):
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_local_cluster_gives_the_same_table(local, tmp_path):
    import distributed
    spec, out, _ = local
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, timeout=60) as cluster:
        r = run_rig("sweep", str(spec), "--out", str(tmp_path / "cluster"),
                    "--scheduler", cluster.scheduler_address, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "4 run now (on tcp://" in r.stdout
    assert (tmp_path / "cluster" / "results.csv").read_bytes() == \
        (out / "results.csv").read_bytes()


@pytest.mark.slow
def test_rerun_skips_done_points_and_runs_only_new_ones(local, tmp_path):
    spec, out, _ = local
    mine = tmp_path / "out"
    shutil.copytree(out, mine)  # copy2: mtimes kept
    before = _mtimes(mine)
    r = run_rig("sweep", str(spec), "--out", str(mine), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "0 run now" in r.stdout and "4 already done" in r.stdout
    assert _mtimes(mine) == before
    wider = tmp_path / "wider.toml"
    wider.write_text(GRID.replace("seed = [1, 2]", "seed = [1, 2, 3]"))
    r = run_rig("sweep", str(wider), "--out", str(mine), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "6 points, 6 done, 0 failed; 2 run now" in r.stdout
    after = _mtimes(mine)
    assert len(after) == 6 and all(after[k] == v for k, v in before.items())
    assert [row["seed"] for row in _rows(mine)] == ["1", "2", "3"] * 2


@pytest.mark.slow
def test_a_failing_point_is_a_row_and_the_rest_complete(tmp_path):
    spec = tmp_path / "reach.toml"
    spec.write_text('[base]\nclock = "inline"\nrun.duration_s = 1.0\n'
                    "[axes]\nplant.wall.d_believed_m = [0.513, 0.9]\n")
    r = run_rig("sweep", str(spec), "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert "failed: point" in r.stderr and "d_believed_m=0.9" in r.stderr
    ok, bad = _rows(tmp_path / "o")
    assert ok["status"] == "done" and ok["error"] == ""
    assert bad["status"] == "failed"
    assert bad["error"].startswith("TrajectoryError: trajectory leaves the workspace")
    assert bad["experiment"] == "wall-transition"  # identity columns from the config
    detail = (tmp_path / "o" / "points" / bad["point"] / "error.txt").read_text()
    assert "Traceback" in detail
    r = run_rig("sweep", str(spec), "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 1 and "1 run now" in r.stdout  # failed points are retried


def _fake_point(cfg, log_dir):
    """A stand-in for run_point: seed 2 kills its worker process."""
    if cfg.run.seed == 2:
        os._exit(3)
    return {"status": "done", "summary": {"seed": cfg.run.seed}}


def test_a_point_that_kills_its_worker_fails_alone():
    points = [sweep.Point(i, {"seed": s}, layer(values={"run.seed": s}), f"p{s}")
              for i, s in enumerate((1, 2, 3, 4, 5))]
    got = {}
    sweep.run_local(points, 2, {}, lambda p, res: got.__setitem__(p.id, res),
                    fn=_fake_point)
    assert sorted(got) == ["p1", "p2", "p3", "p4", "p5"]
    assert got["p2"]["status"] == "failed" and "worker process died" in got["p2"]["error"]
    assert all(got[k]["status"] == "done" for k in ("p1", "p3", "p4", "p5"))


@pytest.mark.parametrize("text,needle", [
    ("[axes\nmode = [1]\n", "TOML syntax error"),
    ("[sweeps]\n", "sweeps: unknown section"),
    ('[sweep]\ndesign = "sobol"\n', "sweep.design: 'sobol' is not one of grid, random"),
    ('[sweep]\ndesign = "random"\npoints = 3\n', "sweep.seed: a random design needs it"),
    ("[sweep]\npoints = 3\n", "sweep.points: only a random design takes it"),
    ("[axes]\nfrobnicate = [1]\n", "axes.frobnicate: unknown axis"),
    ("[axes]\nmode = [1, 6]\n", "point 1 (mode=6): mode: unknown mode 6"),
    ('[axes]\nexperiment = ["nope"]\n', "unknown experiment 'nope'"),
    ("[axes]\nzeta = [0.005, 0.1]\n", "point 1 (zeta=0.1): plant.wall.zeta_m: must be <= 0.05"),
    ("[axes]\nplant.wall.zeta = [0.1]\n", "plant.wall.zeta: unknown key"),
    ("[axes]\nplant.wall.zeta_m = {uniform = [0, 0.01]}\n", "not a grid axis"),
    ("[axes]\nseed = {integers = [5, 1]}\n", "low 5 is above high 1"),
    ("[base]\nseed = 1\n[axes]\nseed = [2]\n", "axes.seed: also set in [base]"),
    ('[base]\nconfig = ["missing.toml"]\n', "no such config file"),
    ('[base]\nclock = "sundial"\n', "'sundial' is not one of"),
])
def test_bad_spec_is_one_line_and_exit_2(tmp_path, capsys, text, needle):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    rc = main(["sweep", str(spec), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0], err
    assert str(spec) in err[0] or "missing.toml" in err[0]
    assert not (tmp_path / "o").exists()  # refused before anything ran


def test_missing_spec_is_one_line(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "no such sweep spec" in capsys.readouterr().err


RANDOM = """\
[sweep]
design = "random"
points = 12
seed = {seed}
[base]
clock = "inline"
[axes]
mode = [2, 3, 4]
zeta = {{uniform = [0.0, 0.0075]}}
task.force_N = {{loguniform = [20.0, 60.0]}}
seed = {{integers = [1, 3]}}
"""


def test_random_design_is_reproducible(tmp_path):
    def points(seed):
        spec = tmp_path / f"r{seed}.toml"
        spec.write_text(RANDOM.format(seed=seed))
        s = sweep.load_spec(spec)
        return [(p.id, p.axes) for p in s.points], s

    a, spec = points(7)
    assert a == points(7)[0]
    assert a != points(8)[0]
    assert len(a) + spec.duplicates == 12
    for _, axes in a:
        assert axes["mode"] in (2, 3, 4) and 0.0 <= axes["zeta"] <= 0.0075
        assert 20.0 <= axes["task.force_N"] <= 60.0 and axes["seed"] in (1, 2, 3)
    p = spec.points[0]
    assert p.cfg.plant.wall.zeta_m == p.axes["zeta"]
    assert p.cfg.task.force_N == p.axes["task.force_N"]
    assert p.cfg.mode.number == p.axes["mode"] and p.cfg.run.clock == "inline"


def test_grid_generators_and_layering(tmp_path):
    spec = tmp_path / "g.toml"
    spec.write_text('[base]\nexperiment = "wall-following"\nforce = 40.0\n'
                    '[axes]\n"plant.wall.zeta_m" = {linspace = [0.0, 0.006, 3]}\n'
                    "mode = {values = [2]}\nseed = {integers = [1, 2]}\n")
    s = sweep.load_spec(spec)
    assert [p.axes["plant.wall.zeta_m"] for p in s.points] == [0.0, 0.0, 0.003, 0.003,
                                                               0.006, 0.006]
    cfg = s.points[0].cfg
    assert cfg.run.experiment == "wall-following" and cfg.task.force_N == 40.0
    assert cfg.force_dsp.rate_hz == 4000.0  # the mode 2 file was laid on
    assert len({p.id for p in s.points}) == 6


@pytest.mark.slow
def test_an_unreachable_scheduler_is_a_config_error():
    with pytest.raises(sweep.ConfigError, match="cannot reach the Dask scheduler"):
        sweep.connect("tcp://127.0.0.1:1", timeout_s=1.0)


def test_scheduler_without_the_cluster_extra_is_one_line_and_exit_2(tmp_path, capsys,
                                                                     monkeypatch):
    """dask and distributed come with the cluster extra only: without them (their import
    made to fail, as on a plain `pip install -e .`) --scheduler is refused in one line
    naming the extra, before any point runs."""
    spec = tmp_path / "grid.toml"
    spec.write_text(GRID)
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` fails
    rc = main(["sweep", str(spec), "--out", str(tmp_path / "o"),
               "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("error: rig sweep: --scheduler needs") and "[cluster]" in err[0]
    assert not (tmp_path / "o").exists()
