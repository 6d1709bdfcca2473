"""The command line as a user meets it: help everywhere, one-line errors, JSON that parses."""

from __future__ import annotations

import json

import pytest

from rig.cli import build_parser
from tests.conftest import run_rig


def _subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


@pytest.mark.parametrize("args", [["--help"]] + [[c, "--help"] for c in _subcommands()])
def test_help_everywhere(args):
    r = run_rig(*args, timeout=60)
    assert r.returncode == 0 and "usage: rig" in r.stdout


@pytest.mark.parametrize("args,needle", [
    (["impact", "--speed", "-0.1"], "--speed"),
    (["impact", "--speed", "fast"], "--speed"),
    (["impact", "--angle", "95"], "--angle"),
    (["impact", "--angle", "0"], "--angle"),
    (["impact", "--elbow", "sideways"], "--elbow"),
    (["impact", "--set", "plant.contact.stiffness=-5"], "plant.contact.stiffness"),
    (["impact", "--set", "plant.contact.stiff=5"], "plant.contact.stiff: unknown key"),
    (["impact", "--set", "plant.arm.p1=heavy"], "plant.arm.p1: expected a number"),
    (["impact", "--config", "/nonexistent.toml"], "no such config file"),
    (["frobnicate"], "invalid choice"),
])
@pytest.mark.slow
def test_bad_input_is_one_line_and_exit_2(args, needle):
    r = run_rig(*args, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_bad_config_file_names_file_and_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[plant.contact]\nstiffness = true\n")
    r = run_rig("impact", "--config", str(p), timeout=60)
    assert r.returncode == 2 and str(p) in r.stderr and "plant.contact.stiffness" in r.stderr


@pytest.mark.slow
def test_impact_json_single_and_sweep():
    r = run_rig("impact", "--speed", "0.1", "--angle", "60", "--elbow", "down", "--json")
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout)
    for key in ("speed_mps", "angle_deg", "elbow", "v_n_before", "v_n_after", "v_t_before",
                "v_t_after", "v_t_after_ideal", "impulse_n", "impulse_t",
                "energy_drop_ratio", "bounces"):
        assert key in row
    assert row["elbow"] == "down" and row["speed_mps"] == 0.1
    r = run_rig("impact", "--sweep", "--json", "--set", "impact.speeds_mps=[0.1]",
                "--set", "impact.angles_deg=[45.0, 90.0]")
    rows = json.loads(r.stdout)
    assert r.returncode == 0 and len(rows) == 4
    assert {(x["angle_deg"], x["elbow"]) for x in rows} == {
        (45.0, "up"), (90.0, "up"), (45.0, "down"), (90.0, "down")}


@pytest.mark.slow
def test_impact_table_has_a_row_per_case():
    r = run_rig("impact", "--sweep", "--set", "impact.speeds_mps=[0.2]")
    assert r.returncode == 0, r.stderr
    table, findings = r.stdout.strip().split("\n\n")
    lines = table.splitlines()
    assert len(lines) == 2 + 8 and "v_t+ ideal" in lines[0]
    assert len(findings.splitlines()) == 4 and "one speed only" in findings
