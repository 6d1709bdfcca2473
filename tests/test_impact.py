"""The five free-impact behaviours of docs/model.md over the thesis's sweep grid."""

from __future__ import annotations

import numpy as np
import pytest

from rig.impact import run_impact, sweep, sweep_findings
from shared.config import layer, load_config


@pytest.fixture(scope="module")
def grid() -> list[dict]:
    return sweep(load_config())


def _by(rows: list[dict], elbow: str) -> dict:
    return {(r["speed_mps"], r["angle_deg"]): r for r in rows if r["elbow"] == elbow}


def test_grid_is_the_thesis_grid(grid):
    assert len(grid) == 24
    assert {r["speed_mps"] for r in grid} == {0.1, 0.2, 0.3}
    assert {r["angle_deg"] for r in grid} == {30.0, 45.0, 60.0, 90.0}


def test_1_normal_speed_always_drops(grid):
    for r in grid:
        assert r["v_n_before"] < 0 < r["v_n_after"]
        assert abs(r["v_n_after"]) < abs(r["v_n_before"])


def test_2_tangential_jump_follows_mobility_and_flips_with_the_elbow(grid):
    # n outward (approach v_n < 0): the jump has the sign of +t^T H n (of -t^T H n with
    # the normal taken into the wall).
    for r in grid:
        assert np.sign(r["v_t_jump"]) == np.sign(r["tHn"])
        assert r["v_t_jump"] == pytest.approx(r["v_t_jump_ideal"], rel=0.05)
    up, down = _by(grid, "up"), _by(grid, "down")
    for key in up:
        assert np.sign(up[key]["v_t_jump"]) == -np.sign(down[key]["v_t_jump"])
    for elbow in (up, down):  # the jump grows with the impact angle
        for s in (0.1, 0.2, 0.3):
            jumps = [abs(elbow[(s, a)]["v_t_jump"]) for a in (30.0, 45.0, 60.0, 90.0)]
            assert np.all(np.diff(jumps) > 0)


def test_3_tangential_impulse_is_at_most_a_tenth_of_normal(grid):
    for r in grid:
        assert r["impulse_n"] > 0
        assert r["impulse_ratio"] <= 0.10


def test_4_the_walls_share_of_the_energy_drop_grows_with_speed(grid):
    """The kinetic energy lost from touch to separation is the wall's dissipation (the
    contact's work: Hunt-Crossley's restitution falls as the approach speeds up) plus the
    joints' Coulomb friction over the contact's 12 ms. The wall's share grows with the
    approach speed everywhere, as the thesis saw the whole drop grow; the friction's share
    falls as 1/v (a force over a distance that grows as v, against K- growing as v^2), so
    at 30 deg and at 45 deg elbow down, where the wall takes least, the sum does not grow
    (docs/plant.md)."""
    for elbow in ("up", "down"):
        rows = _by(grid, elbow)
        for a in (30.0, 45.0, 60.0, 90.0):
            k = [rows[(s, a)]["kinetic_energy_before"] for s in (0.1, 0.2, 0.3)]
            wall = [-rows[(s, a)]["work_contact"] / kk
                    for s, kk in zip((0.1, 0.2, 0.3), k, strict=True)]
            joints = [-rows[(s, a)]["work_joint_friction"] / kk
                      for s, kk in zip((0.1, 0.2, 0.3), k, strict=True)]
            assert wall[0] > 0 and np.all(np.diff(wall) > 0)
            assert joints[0] / joints[2] == pytest.approx(3.0, rel=0.15)
            total = [-rows[(s, a)]["energy_drop_ratio"] for s in (0.1, 0.2, 0.3)]
            both = [w + j for w, j in zip(wall, joints, strict=True)]
            assert total == pytest.approx(both, abs=1e-3)
        for a in (60.0, 90.0):  # where the wall's loss dominates, the whole drop grows
            total = [-rows[(s, a)]["energy_drop_ratio"] for s in (0.1, 0.2, 0.3)]
            assert np.all(np.diff(total) > 0)


def test_4_energy_drop_with_angle_elbow_down_grows_elbow_up_follows_inertia(grid):
    """Elbow down: the drop ratio grows with the impact angle, as the thesis saw. Elbow up
    (same +y travel) it does not, and the rig says why rather than hiding it: K- depends on
    the approach direction through the tip's inertia Lambda = H^-1, and for elbow up the
    45 deg direction lies near the ellipse's light axis while head-on is heavy, so the same
    loss is a larger fraction of a smaller K-. The energy balance is checked at every grid
    point, so the trend comes from the mechanics, not from the integrator."""
    down = _by(grid, "down")
    for s in (0.1, 0.2, 0.3):
        drops = [-down[(s, a)]["energy_drop_ratio"] for a in (30.0, 45.0, 60.0, 90.0)]
        assert np.all(np.diff(drops) > 0)
    for r in grid:  # work-energy theorem over the impact
        dk = r["kinetic_energy_after"] - r["kinetic_energy_before"]
        assert dk < 0
        assert r["work_contact"] + r["work_joint_friction"] == pytest.approx(dk, rel=0.01)
    up = _by(grid, "up")
    for s in (0.1, 0.2, 0.3):  # kinetic energy per speed^2 = u^T Lambda u / 2
        m45 = 2 * up[(s, 45.0)]["kinetic_energy_before"] / s**2
        m90 = 2 * up[(s, 90.0)]["kinetic_energy_before"] / s**2
        assert m90 > 4 * m45
        assert -up[(s, 45.0)]["energy_drop_ratio"] > -up[(s, 90.0)]["energy_drop_ratio"]


def test_5_no_bounce_below_a_small_normal_speed(cfg, grid):
    # cut right at the wall: friction would stop it
    cfg = layer(cfg, values={"impact.cut_distance_m": 2e-6})
    for elbow in ("up", "down"):
        slow = run_impact(cfg, 0.002, 90.0, elbow)
        assert slow["bounces"] == 0
    assert all(r["bounces"] >= 1 for r in grid)  # 0.1 m/s and above always bounce here


def test_restitution_falls_with_normal_approach_speed(grid):
    # Hunt-Crossley damping (docs/plant.md, "Contact model"): 1 - e grows about as c v_n,
    # so at every angle and posture a faster approach rebounds relatively slower
    for elbow in ("up", "down"):
        by = _by(grid, elbow)
        for angle in (30.0, 45.0, 60.0, 90.0):
            e = [by[(v, angle)]["restitution"] for v in (0.1, 0.2, 0.3)]
            assert e[0] > e[1] > e[2] > 0.0, (elbow, angle, e)


def test_the_sweep_says_which_thesis_statements_hold(grid):
    """rig impact --sweep prints the thesis's free-impact statements against its rows;
    the verdicts follow the rows (here the rig's own sweep, and one row changed)."""
    lines = sweep_findings(grid, 180.0)
    assert len(lines) == 4
    safety, drop, slow, energy = lines
    assert safety.endswith(": holds") and "0 of 24 over" in safety
    assert drop.endswith(": holds")
    assert slow.endswith("does NOT hold")  # every case bounces (docs/plant.md)
    assert "does NOT hold" in energy and "5 of 8" in energy
    low = min(grid, key=lambda r: abs(r["v_n_before"]))
    captured = [dict(r, bounces=0) if r is low else r for r in grid]
    assert sweep_findings(captured, 180.0)[2].endswith(": holds")
    assert "does NOT hold" in sweep_findings(grid, 50.0)[0]
