"""Surfaces, the Hunt-Crossley contact law and the true contact state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.contact import ContactParams, contact_force, contact_params
from plant.core import Plant
from plant.ground_truth import ContactMonitor
from shared.config import layer
from shared.surface import cylinder, frame, wall

NO_BURRS = (np.empty(0), np.empty(0), 1e-3)


def _cp(tangential: float = 0.0, damping: float = 5.0) -> ContactParams:
    return ContactParams(3e6, 1.0, damping, 1e-4, tangential, 0.0, 0.0, float("inf"))


def test_wall_frame_conventions():
    s = wall(0.046, 0.513)
    phi, n, t = frame(np.array([0.513, 0.0]), s)
    assert phi == pytest.approx(0.0, abs=1e-15)
    assert n[0] < 0 and t[1] > 0  # outward normal faces the robot, t runs along +y
    assert n @ t == pytest.approx(0.0, abs=1e-15)
    assert frame(np.array([0.4, 0.0]), s)[0] < 0  # free space
    assert frame(np.array([0.6, 0.0]), s)[0] == pytest.approx(0.087 * math.cos(0.046))


def test_cylinder_frame_conventions():
    s = cylinder(0.55, 0.0, 0.08)
    phi, n, t = frame(np.array([0.47, 0.0]), s)
    assert phi == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(n, [-1.0, 0.0], atol=1e-12)
    assert frame(np.array([0.40, 0.0]), s)[0] < 0 and frame(np.array([0.52, 0.0]), s)[0] > 0
    assert n @ t == pytest.approx(0.0, abs=1e-15)


def test_force_is_continuous_at_touch_down_and_hunt_crossley_above_it():
    s = wall(0.0, 0.5)
    for x in (0.4999, 0.5):
        assert contact_force(x, 0.0, 0.1, 0.0, 0.0, s, _cp(), *NO_BURRS)[2] == 0.0
    d, v = 1e-5, 0.05
    f = contact_force(0.5 + d, 0.0, v, 0.0, 0.0, s, _cp(), *NO_BURRS)
    assert f[2] == pytest.approx(3e6 * d * (1 + 5.0 * v))
    assert f[0] == pytest.approx(-f[2])  # pushes the tool back out along n
    # leaving fast: damping would pull; the force is clipped at zero instead
    assert contact_force(0.5 + d, 0.0, -0.5, 0.0, 0.0, s, _cp(), *NO_BURRS)[2] == 0.0


@pytest.mark.parametrize("mode,sign", [(0, -1), (1, 1), (2, -1)])
def test_tangential_force_follows_the_finishing_mode(cfg, mode, sign):
    cfg = layer(cfg, values={"plant.tool.finishing_mode": mode,
                             "plant.tool.friction_coefficient": 0.2})
    cp = contact_params(cfg)._replace(runout=0.0)
    s = wall(0.0, 0.5)
    _, _, fn, ft, _ = contact_force(0.50001, 0.0, 0.0, 0.1, 0.0, s, cp, *NO_BURRS)  # v_t > 0
    assert np.sign(ft) == sign
    xi = {0: 0.2, 1: 0.8, 2: 1.2}[mode]
    assert abs(ft) == pytest.approx(xi * fn, rel=1e-6)


def test_contact_monitor_hysteresis_counts_only_real_departures():
    mon = ContactMonitor(1e-5)
    t = np.arange(8) * 1e-4
    pen = np.array([-2e-6, 1e-6, 2e-6, -5e-6, 1e-6, -2e-5, -3e-5, 1e-6])
    rec = np.zeros((8, 10))
    rec[:, 0], rec[:, 9] = t, pen
    mon.update(rec[:4])
    mon.update(rec[4:])  # chunking must not matter
    assert mon.first_contact_s == pytest.approx(t[0] + (t[1] - t[0]) * 2 / 3)
    assert mon.rebounds == 1  # the -5 um dip is chatter; the -20 um one is a rebound
    assert len(mon.touches) == 2 and mon.in_contact


def test_plant_pressed_into_wall_reaches_static_equilibrium(cfg):
    cfg = layer(cfg, values={"plant.tool.running": False,
                             "plant.surface_finish.burr_height_m": 0.0, "plant.wall.zeta_m": 0.0})
    from shared.arm import inverse_kinematics, jacobian

    q0 = inverse_kinematics(np.array([0.513, 0.0]), 0.36, 0.30, "down")  # on the wall
    plant = Plant(cfg, 1, q0)
    n = np.array([-math.cos(0.046), -math.sin(0.046)])
    tau = jacobian(q0, 0.36, 0.30).T @ (-40.0 * n)  # push 40 N into the wall
    rec = plant.advance(tau, int(0.5 / plant.h))
    assert rec[-1, 7] == pytest.approx(40.0, rel=0.02)
    assert plant.monitor.rebounds == 0 and plant.monitor.in_contact


def test_the_clear_tip_shortcut_gives_the_same_force_as_the_full_law():
    """The RK4 stages skip burrs and runout for a tip further from the surface than both
    can reach; the force must be the full law's wherever that holds."""
    s = wall(0.0, 0.5)
    pos = np.array([-0.002, 0.0, 0.0015])  # two burrs overlap at y = 0
    h = np.array([2e-6, 3e-6, 1e-6])
    cp = ContactParams(3e6, 1.0, 5.0, 1e-4, -0.2, 1e-6, 2 * math.pi * 100, float("inf"))
    reach = float(np.abs(h).sum()) + cp.runout
    rng = np.random.default_rng(4)
    for _ in range(2000):
        x = 0.5 + rng.uniform(-3 * reach, reach)  # clear, within reach, or pressing
        y, t = rng.uniform(-0.004, 0.004), rng.uniform(0.0, 0.05)
        v = rng.uniform(-0.05, 0.05, 2)
        full = contact_force(x, y, v[0], v[1], t, s, cp, pos, h, 1e-3)
        short = contact_force(x, y, v[0], v[1], t, s, cp, pos, h, 1e-3, reach)
        assert short[:4] == full[:4]
        assert short[4] >= full[4]  # where it skipped, an upper bound of the penetration
        if x - 0.5 + reach >= 0.0:
            assert short[4] == full[4]
