"""Off-line trajectory generation (docs/model.md): the host computes the run's desired
motion before anything starts and downloads it to the servo DPRAM as a table, one row per
servo tick of one task cycle, with how many cycles the run repeats it (every cycle plans
the same path, so the table, and what the servo builds from it, does not grow with the
run's length).

Every segment is a quintic in time with position, velocity and acceleration matched at
both ends, so the whole path is C^2. Contact tasks are planned in surface coordinates
(arc s along the believed surface, stand-off u from it along the outward normal), so the
tip arrives at A tangent to the surface with speed v_c and zero normal velocity, and a
surface closer by zeta is met before A with a normal velocity that grows with zeta. A-B
runs toward +s (wall: +y; cylinder: counter-clockwise) or, with the surface's `reverse`
key, toward -s.

Before a run the generator refuses a path that leaves the workspace, passes near the
outstretched or folded singularity, exceeds a joint speed, or needs more than a motor's
peak torque (with the desired contact force included on the contact segments).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.arm import (
    inverse_kinematics,
)
from shared.config import RigConfig
from shared.records import APPROACH, CONTACT, FREE, LEAVE, RETURN
from shared.surface import SurfaceCoords


class TrajectoryError(ValueError):
    """A path the arm cannot follow, worded as one line."""


@dataclass
class Trajectory:
    """The downloaded table: one row per servo tick of a task cycle (row r at time
    r * period into the cycle); tick k of the run is row k % rows of cycle k // rows."""

    period: float
    q: np.ndarray  # (N, 2) desired joint angles
    qd: np.ndarray
    qdd: np.ndarray
    p: np.ndarray  # (N, 2) desired tip position (planned on the believed surface)
    v: np.ndarray
    a: np.ndarray
    phase: np.ndarray  # (N,) int8, FREE..RETURN
    contact_force: np.ndarray  # (N,) desired normal force, N (0 off the surface)
    # (N, 6) surface coordinates s, sd, sdd, u, ud, udd of Cartesian contact-task segments
    # (zeros on joint-space segments): what the servo's trajectory modification edits.
    surf: np.ndarray
    cycles: int = 1  # how many times the run repeats the table

    @property
    def rows(self) -> int:
        """The table's rows: the ticks of one task cycle."""
        return self.q.shape[0]

    def __len__(self) -> int:
        """The run's ticks: every cycle's."""
        return self.rows * self.cycles

    @property
    def duration(self) -> float:
        return len(self) * self.period


def quintic(tau: np.ndarray, T: float, x0: np.ndarray, v0: np.ndarray, a0: np.ndarray,
            x1: np.ndarray, v1: np.ndarray, a1: np.ndarray) -> tuple:
    """Position, velocity, acceleration of the quintic through the given end states,
    evaluated at times tau in [0, T]. x* may be arrays (one column per coordinate)."""
    x0, v0, a0, x1, v1, a1 = (np.atleast_1d(np.asarray(z, dtype=float)) for z in
                              (x0, v0, a0, x1, v1, a1))
    h = x1 - x0
    c0, c1, c2 = x0, v0, a0 / 2.0
    c3 = (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * h - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
    t = np.asarray(tau, dtype=float)[:, None]
    pos = c0 + c1 * t + c2 * t**2 + c3 * t**3 + c4 * t**4 + c5 * t**5
    vel = c1 + 2 * c2 * t + 3 * c3 * t**2 + 4 * c4 * t**3 + 5 * c5 * t**4
    acc = 2 * c2 + 6 * c3 * t + 12 * c4 * t**2 + 20 * c5 * t**3
    return pos, vel, acc


def _jacobians(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """J(q) for every row of q, (N, 2, 2)."""
    s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
    s12, c12 = np.sin(q[:, 0] + q[:, 1]), np.cos(q[:, 0] + q[:, 1])
    J = np.empty((q.shape[0], 2, 2))
    J[:, 0, 0], J[:, 0, 1] = -l1 * s1 - l2 * s12, -l2 * s12
    J[:, 1, 0], J[:, 1, 1] = l1 * c1 + l2 * c12, l2 * c12
    return J


def _tips(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    return np.column_stack((l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 0] + q[:, 1]),
                            l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 0] + q[:, 1])))


def _jdot_qd(q: np.ndarray, qd: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Jdot qd for every row (shared.arm.jacobian_dot_qd, vectorised)."""
    w1, w12 = qd[:, 0] ** 2, (qd[:, 0] + qd[:, 1]) ** 2
    a12 = q[:, 0] + q[:, 1]
    return np.column_stack((-l1 * np.cos(q[:, 0]) * w1 - l2 * np.cos(a12) * w12,
                            -l1 * np.sin(q[:, 0]) * w1 - l2 * np.sin(a12) * w12))


class _Builder:
    """Accumulates segments sampled at the servo period, each starting where the last
    ended (the sample times are global so segments join without a gap)."""

    def __init__(self, cfg: RigConfig) -> None:
        a = cfg.plant.arm
        self.l1, self.l2 = a.l1, a.l2
        self.period = cfg.servo.period_s
        self.elbow = cfg.task.elbow
        self.keys = _path_keys(cfg)
        self.rows: list[tuple] = []
        self.surf_rows: list[np.ndarray] = []
        self.t_end = 0.0

    def whole(self, T: float) -> float:
        """T rounded to whole servo ticks: segments must join on a tick, or the sampled
        path would jump where one ends and the next begins."""
        return max(1, int(round(T / self.period))) * self.period

    def _times(self, T: float) -> np.ndarray:
        k0 = int(round(self.t_end / self.period))
        k1 = int(round((self.t_end + T) / self.period))
        return np.arange(k0, k1) * self.period - self.t_end

    def joint(self, q0: np.ndarray, q1: np.ndarray, T: float, phase: int, force: float = 0.0
              ) -> None:
        """Rest-to-rest quintic in joint space."""
        T = self.whole(T)
        tau = self._times(T)
        self.surf_rows.append(np.zeros((tau.size, 6)))
        z = np.zeros(2)
        q, qd, qdd = quintic(tau, T, q0, z, z, q1, z, z)
        J = _jacobians(q, self.l1, self.l2)
        p = _tips(q, self.l1, self.l2)
        v = np.einsum("nij,nj->ni", J, qd)
        a = np.einsum("nij,nj->ni", J, qdd) + _jdot_qd(q, qd, self.l1, self.l2)
        self._add(q, qd, qdd, p, v, a, phase, force, T)

    def cartesian(self, p: np.ndarray, v: np.ndarray, a: np.ndarray, phase: int, force: float,
                  T: float) -> None:
        """A Cartesian segment already sampled at this builder's times."""
        l1, l2 = self.l1, self.l2
        c2 = (np.sum(p**2, axis=1) - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        bad = np.flatnonzero(np.abs(c2) > 1.0)
        if bad.size:
            x, y = p[bad[0]]
            raise TrajectoryError(f"trajectory leaves the workspace: point ({x:.4f}, {y:.4f}) m "
                                  f"is outside the arm's reach ({self.reach()}); check "
                                  f"{self.keys}")
        s2 = np.sqrt(1.0 - c2**2) * (-1.0 if self.elbow == "up" else 1.0)
        q2 = np.arctan2(s2, c2)
        q1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(l2 * s2, l1 + l2 * c2)
        q = np.column_stack((q1, q2))
        J = _jacobians(q, l1, l2)
        det = np.linalg.det(J)
        sing = np.flatnonzero(np.abs(det) < 1e-9)
        if sing.size:
            x, y = p[sing[0]]
            raise TrajectoryError(f"trajectory passes through a singular point at "
                                  f"({x:.3f}, {y:.3f}) m")
        qd = np.linalg.solve(J, v[:, :, None])[:, :, 0]
        qdd = np.linalg.solve(J, (a - _jdot_qd(q, qd, l1, l2))[:, :, None])[:, :, 0]
        self._add(q, qd, qdd, p, v, a, phase, force, T)

    def reach(self) -> str:
        """The annulus the tip reaches, for the error that a point lies outside it."""
        return (f"{abs(self.l1 - self.l2):.2f} to {self.l1 + self.l2:.2f} m from the base "
                "with plant.arm.l1, l2")

    def _fk(self, q: np.ndarray) -> np.ndarray:
        return np.array([self.l1 * math.cos(q[0]) + self.l2 * math.cos(q[0] + q[1]),
                         self.l1 * math.sin(q[0]) + self.l2 * math.sin(q[0] + q[1])])

    def _add(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p: np.ndarray, v: np.ndarray,
             a: np.ndarray, phase: int, force: float, T: float) -> None:
        self.rows.append((q, qd, qdd, p, v, a, phase, force))
        self.t_end += T

    def build(self, cycles: int) -> Trajectory:
        """One cycle's table, repeated `cycles` times by the run."""
        parts = [np.concatenate([r[i] for r in self.rows]) for i in range(6)]
        phase = np.concatenate([np.full(r[0].shape[0], r[6], np.int8) for r in self.rows])
        force = np.concatenate([np.full(r[0].shape[0], r[7]) for r in self.rows])
        return Trajectory(self.period, *parts, phase, force, np.concatenate(self.surf_rows),
                          cycles)


def _contact_task(cfg: RigConfig) -> Trajectory:
    """C -> D (joint) -> A (approach, tangent) -> B (along the surface) -> E (leave) -> C."""
    task = cfg.task
    b = _Builder(cfg)
    sc = SurfaceCoords(cfg)
    cyl = sc.kind == "cylinder"
    g = task.cylinder if cyl else task.wall
    speed = task.speed
    v_c = g.speed_low_mps if speed == "low" else g.speed_high_mps
    scale = 1.0 if speed == "low" else g.high_speed_time_scale
    T_cd, T_da, T_ab, T_be, T_ec = (b.whole(x * scale) for x in g.segment_times_s)
    if g.reverse:
        # A -> B toward -s (wall: -y; cylinder: clockwise, i.e. +y past the point facing
        # the base). Which way the tip travels decides the sign of the tangential force's
        # inertial coupling into the normal, hence the hybrid law's stability
        # (docs/control.md, "Travel direction").
        v_c = -v_c
    length = v_c * T_ab
    s_a = g.contact_centre_m - length / 2 + (math.pi * sc.R if cyl else 0.0)
    s_b = s_a + length
    s_d, s_e = s_a - v_c * T_da / 2, s_b + v_c * T_be / 2
    u_off = g.standoff_m
    f_d = task.force_N

    def seg(T: float, s0: float, v0: float, s1: float, v1: float, u0: float, u1: float,
            phase: int, force: float) -> None:
        tau = b._times(T)
        s, sd, sdd = quintic(tau, T, s0, v0, 0.0, s1, v1, 0.0)
        u, ud, udd = quintic(tau, T, u0, 0.0, 0.0, u1, 0.0, 0.0)
        p, v, a = sc.to_xy(s[:, 0], u[:, 0], sd[:, 0], ud[:, 0], sdd[:, 0], udd[:, 0])
        b.surf_rows.append(np.column_stack((s, sd, sdd, u, ud, udd)))
        b.cartesian(p, v, a, phase, force, T)

    def ik(s: float, u: float) -> np.ndarray:
        p, _, _ = sc.to_xy(np.array([s]), np.array([u]), *(np.zeros(1),) * 4)
        try:
            return inverse_kinematics(p[0], b.l1, b.l2, b.elbow)
        except ValueError as e:
            raise TrajectoryError(f"trajectory leaves the workspace: {e} ({b.reach()}); "
                                  f"check {b.keys}") from None

    q_c = _home(cfg, b)
    b.joint(q_c, ik(s_d, u_off), T_cd, FREE)
    # The approach carries f_d too: a surface met early (zeta > 0) is pressed with it.
    seg(T_da, s_d, 0.0, s_a, v_c, u_off, 0.0, APPROACH, f_d)
    # On A-B the plan presses the believed surface by preload_depth_m (reached over
    # preload_s): at zeta = 0 the position loop then makes real contact, so the transition
    # logic sees an impact; the tangential motion stays at v_c throughout.
    depth, T_pre = g.preload_depth_m, b.whole(min(g.preload_s * scale, T_ab / 2))
    s_pre = s_a + v_c * T_pre
    seg(T_pre, s_a, v_c, s_pre, v_c, 0.0, -depth, CONTACT, f_d)
    seg(T_ab - T_pre, s_pre, v_c, s_b, v_c, -depth, -depth, CONTACT, f_d)
    seg(T_be, s_b, v_c, s_e, 0.0, -depth, u_off, LEAVE, 0.0)
    b.joint(ik(s_e, u_off), q_c, T_ec, RETURN)
    return b.build(task.cycles)


def _path_keys(cfg: RigConfig) -> str:
    """The keys that place this task's path, so a refusal says what to change."""
    kind, surface = cfg.task.kind, cfg.plant.contact.surface
    if kind == "free-motion-2":
        return "task.free2.center_m and radius_m"
    if surface == "cylinder":
        return "plant.cylinder.center_m and radius_m, task.cylinder.*"
    return "plant.wall.d_believed_m and alpha_rad, task.wall.*"


def _home(cfg: RigConfig, b: _Builder) -> np.ndarray:
    home = cfg.task.home_m
    try:
        return inverse_kinematics(np.array(home), b.l1, b.l2, b.elbow)
    except ValueError as e:
        raise TrajectoryError(f"task.home_m: {e} ({b.reach()})") from None


def _free_motion_1(cfg: RigConfig) -> Trajectory:
    """Both joints from home to the target in 1 s, hold 1 s, back in 1 s."""
    f = cfg.task.free1
    b = _Builder(cfg)
    q0, q1 = np.array(f.home_rad), np.array(f.target_rad)
    b.joint(q0, q1, f.move_s, FREE)
    b.joint(q1, q1, f.hold_s, FREE)
    b.joint(q1, q0, f.move_s, FREE)
    return b.build(cfg.task.cycles)


def _free_motion_2(cfg: RigConfig) -> Trajectory:
    """A circle in Cartesian space, its angle a rest-to-rest quintic (speed rises and falls)."""
    f = cfg.task.free2
    b = _Builder(cfg)
    T = b.whole(f.period_s)
    tau = b._times(T)
    th, thd, thdd = (x[:, 0] for x in quintic(tau, T, 0.0, 0.0, 0.0, 2 * math.pi, 0.0, 0.0))
    c, R = np.array(f.center_m), f.radius_m
    er = np.column_stack((np.cos(th), np.sin(th)))
    et = np.column_stack((-np.sin(th), np.cos(th)))
    p = c + R * er
    v = (R * thd)[:, None] * et
    a = (R * thdd)[:, None] * et - (R * thd**2)[:, None] * er
    b.surf_rows.append(np.zeros((tau.size, 6)))
    b.cartesian(p, v, a, FREE, 0.0, T)
    return b.build(cfg.task.cycles)


def generate(cfg: RigConfig) -> Trajectory:
    """The run's trajectory table, checked against the arm's limits."""
    kind = cfg.task.kind
    if kind == "free-motion-1":
        traj = _free_motion_1(cfg)
    elif kind == "free-motion-2":
        traj = _free_motion_2(cfg)
    else:
        traj = _contact_task(cfg)
    check(cfg, traj)
    return traj


def check(cfg: RigConfig, traj: Trajectory) -> None:
    """Refuse a table the arm cannot follow: not finite, past the joint limit switches,
    singular, too fast or torque-infeasible (its one cycle: every cycle repeats it, so
    the first failure is in the first)."""
    a, m = cfg.plant.arm, cfg.plant.motor
    p1, p2, p3 = a.p1, a.p2, a.p3
    limit = np.array(m.torque_limit) * cfg.task.torque_margin
    qd_max = 2 * math.pi * m.speed_limit_rev_s
    min_sin = cfg.task.min_sin_q2
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    times = np.arange(traj.rows) * traj.period
    bad = np.flatnonzero(~(np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1)
                           & np.all(np.isfinite(qdd), axis=1)))
    if bad.size:  # NaN fails every comparison below: it must be caught first
        raise TrajectoryError(f"trajectory is not finite at t = {times[bad[0]]:.3f} s "
                              "(the plan's keys give it no solution there)")
    switches = np.array(cfg.servo.joint_limits_rad)
    past = np.flatnonzero(np.any((q < switches[:, 0]) | (q > switches[:, 1]), axis=1))
    if past.size:  # the servo's limit switches would stop the arm on its own plan
        k = past[0]
        j = int(np.argmax((q[k] < switches[:, 0]) | (q[k] > switches[:, 1])))
        raise TrajectoryError(
            f"trajectory passes joint {j + 1}'s limit switch: q{j + 1} = {q[k, j]:.4f} rad at "
            f"t = {times[k]:.3f} s, outside servo.joint_limits_rad[{j}] = "
            f"[{switches[j, 0]:g}, {switches[j, 1]:g}]")
    cart = (traj.phase != FREE) | (cfg.task.kind == "free-motion-2")
    near = np.flatnonzero(cart & (np.abs(np.sin(q[:, 1])) < min_sin))
    if near.size:
        k = near[0]
        raise TrajectoryError(
            f"trajectory comes within sin(q2) = {abs(math.sin(q[k, 1])):.3f} of a "
            f"singular point at t = {times[k]:.3f} s (limit task.min_sin_q2 = {min_sin})")
    fast = np.flatnonzero(np.any(np.abs(qd) > qd_max, axis=1))
    if fast.size:
        k = fast[0]
        j = int(np.argmax(np.abs(qd[k])))
        raise TrajectoryError(f"trajectory exceeds the joint speed limit at joint {j + 1}: "
                              f"{abs(qd[k, j]):.1f} rad/s at t = {times[k]:.3f} s, over "
                              f"{qd_max:.1f} rad/s (plant.motor.speed_limit_rev_s = "
                              f"{m.speed_limit_rev_s:g} rev/s)")
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    h = p3 * s2
    tau = np.column_stack((
        (p1 + 2 * p3 * c2) * qdd[:, 0] + (p2 + p3 * c2) * qdd[:, 1]
        - h * qd[:, 1] * qd[:, 0] - h * (qd[:, 0] + qd[:, 1]) * qd[:, 1],
        (p2 + p3 * c2) * qdd[:, 0] + p2 * qdd[:, 1] + h * qd[:, 0] ** 2))
    if cfg.plant.contact.surface != "none" and np.any(traj.contact_force > 0):
        sc = SurfaceCoords(cfg)
        n = (np.tile(sc.n, (traj.rows, 1)) if sc.kind != "cylinder"
             else (traj.p - sc.c) / np.linalg.norm(traj.p - sc.c, axis=1)[:, None])
        J = _jacobians(q, a.l1, a.l2)
        tau = tau - np.einsum("nji,nj->ni", J, n) * traj.contact_force[:, None]
    over = np.abs(tau) > limit
    rows = np.flatnonzero(np.any(over, axis=1))
    if rows.size:
        k = rows[0]
        j = int(np.argmax(over[k]))
        raise TrajectoryError(
            f"trajectory needs {abs(tau[k, j]):.1f} N m at joint {j + 1} at t = {times[k]:.3f} s, "
            f"over its limit of {limit[j]:.1f} N m (task.torque_margin "
            f"{cfg.task.torque_margin:g} x plant.motor.torque_limit[{j}] "
            f"{m.torque_limit[j]:g} N m)")


def _radial(p: np.ndarray, c: np.ndarray) -> np.ndarray:
    d = p - c
    return d / np.linalg.norm(d)
