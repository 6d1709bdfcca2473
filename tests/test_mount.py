"""The tool's compliant mount (plant/mount.py): the sensor reads the contact through the
tool's inertia, and reads the contact force itself once the tool has stopped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.core import Plant
from plant.dynamics import FN, FX, FY, PEN, T
from rig.impact import run_impact
from shared.arm import inverse_kinematics, jacobian
from shared.config import RigConfig, layer
from shared.surface import frame, true_surface


def _with_mount(cfg: RigConfig, mass: float) -> RigConfig:
    return layer(cfg, values={"plant.tool.mount_mass_kg": mass, "plant.tool.running": False,
                              "plant.contact.surface": "wall"})


def _head_on(cfg: RigConfig, speed: float = 0.1, steps: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Records of a free, torque-less head-on impact, and the wall's outward normal."""
    surf = true_surface(cfg)
    arm = cfg.plant.arm
    p_contact = np.array([surf.d, 0.0])
    _, n, _ = frame(p_contact, surf)
    p0 = p_contact + 0.5e-3 * n
    q0 = inverse_kinematics(p0, arm.l1, arm.l2, "up")
    qd0 = np.linalg.solve(jacobian(q0, arm.l1, arm.l2), -speed * n)
    plant = Plant(cfg, 1, q0, qd0)
    return plant.advance(np.zeros(2), steps), n


def test_rigid_tool_sensor_force_is_the_contact_force(cfg):
    rec, n = _head_on(_with_mount(cfg, 0.0))
    arm_side = rec[:, [FX, FY]] @ n
    np.testing.assert_allclose(arm_side, rec[:, FN], atol=1e-9)


def test_the_sensor_reads_the_impact_later_through_the_tools_inertia(cfg):
    # against a wall as stiff as the mount (1.5e6 N/m, the studied rigid fixture of
    # docs/plant.md): the default sheet, 1.2e5 N/m, is far softer than the mount, and
    # through it the tool and the arm stop almost together
    c = layer(_with_mount(cfg, 0.8),
              values={"plant.contact.stiffness": 1.5e6, "plant.contact.damping_s_per_m": 30.0})
    rec, n = _head_on(c)
    arm_side = rec[:, [FX, FY]] @ n
    touch = int(np.flatnonzero(rec[:, PEN] > 0)[0])
    # the wall stops the tool first: its first lobe of contact force reaches the arm only
    # through the mount, later and smaller
    early = slice(touch, touch + 4)  # the first 0.4 ms
    assert np.max(rec[early, FN]) > 80.0
    assert np.max(arm_side[early]) < 0.5 * np.max(rec[early, FN])

    def half_time(f: np.ndarray) -> float:
        return float(rec[int(np.flatnonzero(f >= 0.5 * np.max(f))[0]), T])

    assert half_time(arm_side) > half_time(rec[:, FN]) + 2e-4
    # and once the tool has left the wall the sensor still rings: the tool's inertia
    after = np.flatnonzero((rec[:, T] > rec[touch, T]) & (rec[:, FN] == 0.0))
    assert after.size and np.max(np.abs(arm_side[after])) > 5.0


def test_a_steadily_pressed_tool_passes_the_contact_force_to_the_sensor(cfg):
    c = _with_mount(cfg, 0.8)
    surf = true_surface(c)
    arm = c.plant.arm
    _, n, _ = frame(np.array([surf.d, 0.0]), surf)
    q0 = inverse_kinematics(np.array([surf.d, 0.0]) + 1e-5 * n, arm.l1, arm.l2, "up")
    plant = Plant(c, 1, q0)
    push = 30.0  # N into the wall, as a joint torque
    tau = jacobian(q0, arm.l1, arm.l2).T @ (-push * n)
    rec = plant.advance(tau, 5000)  # 0.5 s: the mount's ringing has died out
    arm_side = rec[-200:, [FX, FY]] @ n
    assert np.mean(rec[-200:, FN]) == pytest.approx(np.mean(arm_side), rel=0.01)
    assert np.mean(arm_side) == pytest.approx(push, rel=0.1)


def test_impact_study_reads_the_peak_as_the_force_dsp_does(cfg):
    rigid = run_impact(_with_mount(cfg, 0.0), 0.1, 90.0, "up")
    mounted = run_impact(_with_mount(cfg, 0.8), 0.1, 90.0, "up")
    for r in (rigid, mounted):
        # sampled at 2 kHz behind the 500 Hz anti-alias filter: at most the true peak
        assert 0 < r["observed_peak_force_N"] <= r["peak_force_N"] * 1.05
        assert math.isfinite(r["restitution"])
    # the tool, lighter than the arm's effective mass, meets the wall first
    assert mounted["peak_force_N"] < rigid["peak_force_N"]
