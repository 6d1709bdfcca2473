"""The free-impact study of thesis section 5.3.1: the tip is sent at the true wall with a
given speed and impact angle, torques are cut just before contact, and what the plant does
is compared with the ideal-impact prediction from the tip's mobility H = J M^-1 J^T.

Angles are between the approach direction and the wall (90 deg is head-on). Velocities are
reported along our n (outward normal, so approach is v_n < 0) and t (the wall's reference
tangent, +y, which is also the tangential direction of every oblique approach here).
With n outward the ideal tangential jump is -(t^T H n / n^T H n)(1 + e_n) v_n-, whose sign
is that of +t^T H n because v_n- < 0; with the normal taken into the wall, as in the
thesis's figures, the same jump has the sign of -t^T H n.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from force_dsp.adc import Adc
from force_dsp.core import ForceDspCore, sample_times_ns
from plant.core import Plant
from plant.dynamics import FN, FT, FX, FY, PEN, Q1, Q2, QD1, QD2, RECORD_WIDTH
from shared.analog import AnalogLines
from shared.arm import friction_terms, inverse_kinematics, jacobian, kinetic_energy, tip_mobility
from shared.config import RigConfig, layer
from shared.surface import frame, wall

FIELDS = (
    "speed_mps", "angle_deg", "elbow", "v_n_before", "v_n_after", "v_t_before", "v_t_after",
    "v_t_after_ideal", "v_t_jump", "v_t_jump_ideal", "tHn", "restitution", "impulse_n",
    "impulse_t", "impulse_ratio", "kinetic_energy_before", "kinetic_energy_after",
    "work_contact", "work_joint_friction",
    "energy_drop_ratio", "bounces", "peak_force_N", "observed_peak_force_N",
    "contact_duration_s",
)


class ImpactError(ValueError):
    """The impact asked for cannot happen (unreachable point, tip stopped short)."""


def _study_config(cfg: RigConfig) -> RigConfig:
    """The study's plant: the straight wall, tool not running (no shaking, no runout)."""
    return layer(cfg, values={"plant.contact.surface": "wall", "task.kind": "wall",
                              "plant.tool.running": False})


def sensor_peak_N(cfg: RigConfig, lines: np.ndarray, h: float) -> float:
    """The largest force (in the sensor's plane) the force DSP reads from the plant's
    analog lines (ANALOG rows from t = 0, in step order) at its own rate: what its
    safety check sees. The bias is the first sample's (the tool is then in free air)."""
    c = layer(cfg, values={"force_dsp.filter": "none", "force_dsp.sync_with_servo": False})
    core, adc = ForceDspCore(c), Adc.from_config(c)
    ring = AnalogLines(h, lines.size + 2)
    ring.append_lines(lines)
    times = sample_times_ns(c, 0, int(lines["step"][-1]) * int(round(h * 1e9)))
    first = ring.sample(times[:1] * 1e-9)
    counts, _ = adc.convert_many(first[:, :6])
    core.bias_v, core.bias_temp = counts[0] * core.lsb, float(first[0, 6])
    recs = core.sample_and_process(ring, adc, times[1:])
    return float(np.max(np.hypot(recs["wrench"][:, 0], recs["wrench"][:, 1])))


def run_impact(cfg: RigConfig, speed: float, angle_deg: float, elbow: str) -> dict:
    """One free impact; returns the FIELDS as a dict (SI units)."""
    c = _study_config(cfg)
    arm = c.plant.arm
    beta = np.array([arm.p1, arm.p2, arm.p3])
    l1, l2 = arm.l1, arm.l2
    w = c.plant.wall
    surf = wall(w.alpha_rad, w.d_believed_m - w.zeta_m)
    study = c.impact
    y_c = study.contact_y_m
    p_contact = np.array([surf.d - y_c * math.tan(surf.alpha), y_c])
    _, n, t = frame(p_contact, surf)
    theta = math.radians(angle_deg)
    u = math.sin(theta) * (-n) + math.cos(theta) * t
    p_cut = p_contact - (study.cut_distance_m / math.sin(theta)) * u
    try:
        q0 = inverse_kinematics(p_cut, l1, l2, elbow)
    except ValueError as e:
        raise ImpactError(str(e)) from None
    qd0 = np.linalg.solve(jacobian(q0, l1, l2), speed * u)

    plant = Plant(c, c.run.seed, q0, qd0, tangential=-study.friction_coefficient)
    lines0 = plant.front_end.last_lines.copy()
    zero = np.zeros(2)
    h = plant.h
    # Free flight to the wall (torques already cut), then the watch window.
    t_flight = 4.0 * study.cut_distance_m / (speed * math.sin(theta)) + 0.01
    start = np.zeros((1, RECORD_WIDTH))
    start[0, [Q1, Q2, QD1, QD2]] = plant.state[:4]
    start[0, PEN] = -study.cut_distance_m
    n_steps = int(math.ceil((t_flight + study.window_s) / h))
    rec = np.vstack((start, plant.advance(zero, n_steps)))
    lines = np.concatenate((lines0, plant.front_end.last_lines))
    touch = np.flatnonzero(rec[:, PEN] > 0.0)
    if touch.size == 0:
        raise ImpactError(
            f"the tip never reached the wall at {speed} m/s, {angle_deg} deg: joint friction "
            f"stopped it within the cut distance ({study.cut_distance_m} m); lower "
            "impact.cut_distance_m or raise the speed")
    k0 = int(touch[0])
    rec = rec[: k0 + int(math.ceil(study.window_s / h))]
    after = np.flatnonzero(rec[k0:, PEN] <= 0.0)
    k1 = k0 + int(after[0]) if after.size else rec.shape[0] - 1

    def tip_velocity(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = rec[k, [Q1, Q2]]
        qd = rec[k, [QD1, QD2]]
        return q, qd, jacobian(q, l1, l2) @ qd

    q_b, qd_b, v_b = tip_velocity(k0 - 1)
    q_a, qd_a, v_a = tip_velocity(k1)
    vn_b, vt_b = float(n @ v_b), float(t @ v_b)
    vn_a, vt_a = float(n @ v_a), float(t @ v_a)
    H = tip_mobility(q_b, beta, l1, l2)
    tHn, nHn = float(t @ H @ n), float(n @ H @ n)
    e_n = -vn_a / vn_b
    jump_ideal = -(tHn / nHn) * (1.0 + e_n) * vn_b
    k_minus = kinetic_energy(q_b, qd_b, beta)
    k_plus = kinetic_energy(q_a, qd_a, beta)
    # Work done on the arm from touch to separation, by the wall and by joint friction:
    # the energy balance that makes the drop ratio what it is.
    span = rec[k0 - 1:k1 + 1]
    w_contact = w_joint = 0.0
    for row in span[1:]:
        q, qd = row[[Q1, Q2]], row[[QD1, QD2]]
        w_contact += float(row[[FX, FY]] @ (jacobian(q, l1, l2) @ qd)) * h
        w_joint += float(np.dot(friction_terms(qd[0], qd[1], plant.arm), qd)) * h
    imp_n = float(np.sum(rec[k0:k1 + 1, FN]) * h)
    imp_t = float(np.sum(rec[k0:k1 + 1, FT]) * h)
    plant.monitor.losses = [x for x in plant.monitor.losses if x <= rec[-1, 0]]
    return {
        "speed_mps": speed, "angle_deg": angle_deg, "elbow": elbow,
        "v_n_before": vn_b, "v_n_after": vn_a, "v_t_before": vt_b, "v_t_after": vt_a,
        "v_t_after_ideal": vt_b + jump_ideal, "v_t_jump": vt_a - vt_b,
        "v_t_jump_ideal": jump_ideal, "tHn": tHn, "restitution": e_n,
        "impulse_n": imp_n, "impulse_t": imp_t,
        "impulse_ratio": abs(imp_t) / imp_n if imp_n > 0 else 0.0,
        "kinetic_energy_before": k_minus, "kinetic_energy_after": k_plus,
        "work_contact": w_contact, "work_joint_friction": w_joint,
        "energy_drop_ratio": (k_plus - k_minus) / k_minus,
        "bounces": plant.monitor.rebounds,
        "peak_force_N": float(np.max(rec[k0:, FN])),
        "observed_peak_force_N": sensor_peak_N(c, lines, h),
        "contact_duration_s": (k1 - k0 + 1) * h,
    }


def sweep(cfg: RigConfig, on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """The thesis's grid (config impact.speeds_mps x angles_deg x elbows)."""
    study = cfg.impact
    grid: Iterable[tuple[float, float, str]] = (
        (s, a, e) for e in study.elbows for s in study.speeds_mps for a in study.angles_deg
    )
    results = []
    for s, a, e in grid:
        r = run_impact(cfg, s, a, e)
        results.append(r)
        if on_result is not None:
            on_result(r)
    return results


def sweep_findings(rows: Sequence[dict], limit_N: float) -> list[str]:
    """The thesis's free-impact statements (section 5.3.1) against a sweep's rows, one
    line each, saying whether each holds (docs/plant.md, "The free impact against the
    thesis")."""
    def verdict(ok: bool) -> str:
        return "holds" if ok else "does NOT hold"

    read = [r["observed_peak_force_N"] for r in rows]
    over = sum(f > limit_N for f in read)
    out = [f"safety limit: read peaks {min(read):.0f}-{max(read):.0f} N, {over} of {len(rows)} "
           f"over the force DSP's {limit_N:.0f} N (thesis: every impact at these speeds "
           f"stayed under it): {verdict(over == 0)}"]
    drops = sum(abs(r["v_n_after"]) < abs(r["v_n_before"]) for r in rows)
    out.append(f"normal speed drops at the impact in {drops} of {len(rows)} "
               f"(thesis: always): {verdict(drops == len(rows))}")
    slow = min(rows, key=lambda r: abs(r["v_n_before"]))
    bouncing = sum(r["bounces"] > 0 for r in rows)
    out.append(f"no bounce below a small normal speed: the slowest normal approach "
               f"({abs(slow['v_n_before']):.3f} m/s) bounces {slow['bounces']} time(s), "
               f"restitution {slow['restitution']:.2f}; {bouncing} of {len(rows)} bounce "
               f"(thesis: the slow ones do not): {verdict(slow['bounces'] == 0)}")
    series: dict[tuple[float, str], list[tuple[float, float]]] = {}
    for r in rows:
        series.setdefault((r["angle_deg"], r["elbow"]), []).append(
            (r["speed_mps"], -r["energy_drop_ratio"]))
    grows = [all(b > a for a, b in itertools.pairwise(d for _, d in sorted(v)))
             for v in series.values() if len(v) > 1]
    if grows:
        out.append(f"the kinetic-energy drop ratio grows with the approach speed in "
                   f"{sum(grows)} of {len(grows)} (angle, elbow) series (thesis: it grows): "
                   f"{verdict(all(grows))}")
    else:
        out.append("the kinetic-energy drop ratio against the approach speed: one speed "
                   "only, nothing to compare")
    return out

