"""`rig report`: the figures of a short real run, written through the CLI, and what makes
them readable (labelled axes with units, legends, the walls drawn in)."""

from __future__ import annotations

import json
import re
import shutil
import struct

import pytest

from tests.conftest import run_rig

# the wall task at high speed, its segments a quarter as long: two 3 s cycles
SHORT = ("--clock", "inline", "--speed", "high", "--set", "task.wall.high_speed_time_scale=0.25",
         "--cycles", "2")
PNGS = ("normal_force.png", "tracking_error.png", "path.png", "error_l2.png",
        "estimates.png", "spectrum.png")
UNIT = re.compile(r"\[.+\]|\(.+\)")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    r = run_rig("run", *SHORT, "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def run_data(run_dir):
    from rig.report import load_run

    return load_run(run_dir)[0]


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.slow
def test_rig_report_writes_every_figure_and_an_index_that_shows_them(run_dir):
    r = run_rig("report", str(run_dir), timeout=300)
    assert r.returncode == 0, r.stderr
    report = run_dir / "report"
    printed = r.stdout.split()
    for name in PNGS:
        path = report / name
        assert str(path) in printed
        w, h = _png_size(path)
        assert w >= 600 and h >= 400, (name, w, h)
        assert 20_000 < path.stat().st_size < 2_000_000, name
    index = (report / "index.html").read_text()
    assert str(report / "index.html") in printed
    for name in PNGS:
        assert f'src="{name}"' in index
    summary = json.loads((run_dir / "summary.json").read_text())
    assert f"{summary['peak_normal_force_N']:.1f} N" in index  # the summary table
    assert "predates" not in index  # the config came from the log


@pytest.mark.slow
def test_report_out_flag_and_an_mcap_path(run_dir, tmp_path):
    r = run_rig("report", str(run_dir / "run.mcap"), "--out", str(tmp_path / "rep"),
                timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == sorted(
        [*PNGS, "index.html"])


@pytest.mark.slow
def test_a_run_that_is_not_there_or_not_a_log_is_one_line_and_exit_2(tmp_path):
    r = run_rig("report", str(tmp_path / "nowhere"), timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "run.mcap" in r.stderr
    (tmp_path / "run.mcap").write_bytes(b"not an mcap file at all")
    r = run_rig("report", str(tmp_path), timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not a readable run log" in r.stderr


@pytest.mark.slow
def test_every_panel_is_labelled_with_units_and_has_a_legend(run_data):
    from rig.report import FIGURES

    for name, build, _ in FIGURES:
        fig = build(run_data)
        assert fig.get_suptitle() and "wall-transition" in fig.get_suptitle(), name
        assert "mode 5" in fig.get_suptitle() and "transition control" in fig.get_suptitle()
        for ax in fig.axes:
            assert UNIT.search(ax.get_ylabel()), (name, ax.get_ylabel())
            siblings = ax.get_shared_x_axes().get_siblings(ax)
            assert any(UNIT.search(a.get_xlabel()) for a in siblings), (name, ax.get_title())
        assert fig.legends or any(ax.get_legend() for ax in fig.axes), name


@pytest.mark.slow
def test_the_force_figure_draws_the_set_point_and_the_path_both_walls(run_data):
    from rig.report import fig_normal_force, fig_path

    labels = {ln.get_label() for ax in fig_normal_force(run_data).axes for ln in ax.lines}
    assert {"set point $f_{nd}$", "true $f_n$ (plant)", "first contact (plant)"} <= labels
    fig = fig_path(run_data)
    assert len(fig.axes) == 2  # the whole task and the first impact
    for ax in fig.axes:
        assert ax.get_aspect() == 1.0
        lines = {ln.get_label(): ln for ln in ax.lines}
        true = next(ln for lab, ln in lines.items() if lab.startswith("true wall"))
        believed = next(ln for lab, ln in lines.items() if lab.startswith("believed wall"))
        # the true wall is zeta closer than the believed one (x in mm at the same y)
        gap = believed.get_xdata()[0] - true.get_xdata()[0]
        assert gap == pytest.approx(run_data.cfg.plant.wall.zeta_m * 1e3)


@pytest.mark.slow
def test_a_log_of_an_older_rig_opens_with_the_keys_it_still_has(run_dir, tmp_path):
    import json

    from rig.recorder import CONFIG_METADATA, Recorder, read_channels
    from rig.report import load_run

    old = tmp_path / "older"
    old.mkdir()
    stored = json.loads(json.dumps(load_run(run_dir)[0].cfg.model_dump()))
    stored["plant"]["contact"]["old_key"] = 1.0  # a key since dropped
    del stored["plant"]["tool"]["mount_mass_kg"]  # a key added since
    stored["plant"]["wall"]["zeta_m"] = 0.004
    messages = read_channels(run_dir / "run.mcap")
    with Recorder(old / "run.mcap") as rec:  # the record as an older rig wrote it
        rec._w.add_metadata(CONFIG_METADATA, {"json": json.dumps(stored)})
        for topic, msgs in messages.items():
            for t, m in msgs:
                rec.write(topic, t, m)
    data, _ = load_run(old)
    assert data.config_source.startswith("log (without plant.contact.old_key")
    assert data.cfg.plant.wall.zeta_m == 0.004  # what the log stores is what it reads
    assert data.cfg.plant.tool.mount_mass_kg == 0.0  # the default in the missing key's place


@pytest.mark.slow
def test_a_log_without_the_config_record_is_rebuilt_from_the_summary(run_dir, tmp_path):
    from rig.recorder import Recorder, read_channels
    from rig.report import load_run, write_report

    old = tmp_path / "old"
    old.mkdir()
    shutil.copy(run_dir / "summary.json", old / "summary.json")
    messages = read_channels(run_dir / "run.mcap")
    with Recorder(old / "run.mcap") as rec:  # as the recorder wrote logs before the record
        for topic, msgs in messages.items():
            for t, m in msgs:
                rec.write(topic, t, m)
    data, _ = load_run(old)
    assert data.config_source == "summary.json"
    # what summary.json names survives; the --speed and --set of the run do not
    assert data.cfg.plant.wall.zeta_m == 0.005 and data.cfg.mode.number == 5
    paths = write_report(old)
    assert "predates the config record" in (old / "report" / "index.html").read_text()
    assert len(paths) == len(PNGS) + 1


@pytest.mark.slow
def test_a_summary_that_is_not_an_object_or_a_log_of_other_payloads_is_one_line(run_dir,
                                                                                tmp_path):
    """A summary.json holding a list, and a log under the rig's topic names whose
    messages are another program's: one line each, exit 2, no traceback."""
    listed = tmp_path / "listed"
    listed.mkdir()
    shutil.copy(run_dir / "run.mcap", listed / "run.mcap")
    (listed / "summary.json").write_text("[1, 2]\n")
    r = run_rig("report", str(listed), "--out", str(tmp_path / "a"), timeout=60)
    assert r.returncode == 2 and "not a run summary" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1

    from mcap.writer import Writer

    from rig.recorder import CONFIG_METADATA, read_config

    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(CONFIG_METADATA, {"json": json.dumps(read_config(run_dir / "run.mcap"))})
        sid = w.register_schema(name="other", encoding="jsonschema", data=b"{}")
        ch = w.register_channel(topic="/servo/tick", message_encoding="json", schema_id=sid)
        for i in range(3):
            w.add_message(ch, log_time=i, publish_time=i, data=json.dumps({"x": i}).encode())
        w.finish()
    r = run_rig("report", str(other), "--out", str(tmp_path / "b"), timeout=60)
    assert r.returncode == 2 and "not the rig's" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
