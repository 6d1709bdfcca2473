"""What a free-motion user looks for: summary.json's per-cycle tracking error L2 (tip and
each joint), the printed table showing it for a run without contact, and every title
naming the law that ran (a plug-in law by its import path, never "transition control")."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import rig
from rig.cli import main


@pytest.fixture(scope="module")
def free_motion(tmp_path_factory):
    out = tmp_path_factory.mktemp("fm")
    return rig.run(experiment="free-motion-2", clock="inline", cycles=3, out=out), out


def test_summary_has_the_tracking_error_l2_of_every_cycle(free_motion):
    r, _ = free_motion
    l2 = r.summary["tracking_error_l2"]
    assert set(l2) == {"tip_m", "q1_rad", "q2_rad"}
    assert all(len(v) == 3 and all(x > 0 for x in v) for v in l2.values())
    tick = r.frame("/servo/tick")
    T = r.config.servo.period_s
    for c in range(3):  # the joints' errors, from the telemetry, by the definition
        e = tick[tick["cycle"] == c]
        assert l2["q1_rad"][c] == pytest.approx(math.sqrt(np.sum((e.q1 - e.q1_d) ** 2) * T))
        assert l2["q2_rad"][c] == pytest.approx(math.sqrt(np.sum((e.q2 - e.q2_d) ** 2) * T))
    # the adaptive law learns the arm: the later cycles track better than the first
    assert l2["tip_m"][2] < l2["tip_m"][0]
    # the tip's error is the joints' seen at the tip: of the order of a link's length times
    assert 0.05 < l2["tip_m"][0] / math.hypot(l2["q1_rad"][0], l2["q2_rad"][0]) < 1.0


@pytest.mark.slow
def test_the_table_of_a_run_without_contact_shows_them(free_motion, capsys, tmp_path):
    r, _ = free_motion
    argv = ["run", "--experiment", "free-motion-2", "--clock", "inline", "--cycles", "3",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("free-motion-2: mode 5, adaptive control,")
    assert "tracking error L2 per cycle" in out
    tip = next(line for line in out.splitlines() if "tip mm s^1/2" in line)
    assert [float(x) for x in tip.split()[3:]] == pytest.approx(
        [v * 1e3 for v in r.summary["tracking_error_l2"]["tip_m"]], abs=5e-4)
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tracking_error_l2"] == \
        r.summary["tracking_error_l2"]


def test_a_contact_run_keeps_its_table(capsys, tmp_path):
    assert main(["run", "--clock", "inline", "--set", "run.duration_s=4.0",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert ", transition control," in out and "tracking error L2" not in out


@pytest.mark.slow
def test_a_plug_in_laws_report_names_the_plug_in(tmp_path):
    r = rig.run(experiment="impedance-example", clock="inline",
                set={"run.duration_s": 4.0}, out=tmp_path)
    written = r.report()
    page = (tmp_path / "report" / "index.html").read_text()
    assert "law rig_examples.impedance:CartesianImpedance" in page
    assert "transition control" not in page and len(written) == 7
    from rig.report import load_run

    assert load_run(tmp_path)[0].title.startswith(
        "impedance-example, mode 5, law rig_examples.impedance:CartesianImpedance")


def test_free_motion_titles_name_the_motion_law(free_motion):
    from rig.report import load_run

    _, out = free_motion
    assert load_run(out)[0].title == "free-motion-2, mode 5, adaptive control"
