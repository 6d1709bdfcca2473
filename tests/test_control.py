"""The control laws against their Lyapunov functions (docs/model.md) and the thesis's
free-motion and adaptation results, on the inline rig.

Bounds on V: the laws are continuous-time results run by a 250 Hz sampled controller with
held torques, a quantised resolver and velocity, Euler-integrated adaptation and an
unmodelled compliant contact, so V may rise between ticks. The tests bound how far V ever
climbs back above its running minimum (stated per test, as a fraction of V at the start)."""

from __future__ import annotations

import numpy as np
import pytest

from host.trajectory import generate
from shared.arm import mass_matrix, regressor
from shared.config import CONFIG_DIR, load_config
from tests.rigrun import run

BETA = np.array([3.162, 0.12, 0.18])
FRICTIONLESS = ("plant.friction.coulomb=[0.0, 0.0]", "plant.friction.viscous=[0.0, 0.0]")


def _ev_energy(tick: dict, rows: np.ndarray) -> np.ndarray:
    out = np.empty(rows.size)
    for n, i in enumerate(rows):
        q = np.array([tick["q1"][i], tick["q2"][i]])
        ev = np.array([tick["ev1"][i], tick["ev2"][i]])
        out[n] = 0.5 * ev @ mass_matrix(q, BETA) @ ev
    return out


def _max_rise(V: np.ndarray) -> float:
    """The largest V(t) - min_{s <= t} V(s): how far V ever climbs back."""
    return float(np.max(V - np.minimum.accumulate(V)))


def _motion_V(*overrides: str) -> np.ndarray:
    _, tel, cfg = run("free-motion-2", None, "task.cycles=1", *FRICTIONLESS, *overrides)
    tick = tel["/servo/tick"]
    G = np.array(cfg.servo.adaptation_gain)
    bt = np.column_stack([tick[f"beta{i}"] for i in (1, 2, 3)]) - BETA
    return _ev_energy(tick, np.arange(tick["k"].size)) + 0.5 * np.sum(bt**2 / G, axis=1)


def test_adaptive_motion_law_lyapunov_function_does_not_grow():
    # V = 1/2 e_v^T M e_v + 1/2 beta_tilde^T G^-1 beta_tilde, free motion 2, no friction.
    V4 = _motion_V()
    assert V4[-1] < 0.25 * V4[0]  # one 4 s cycle
    assert _max_rise(V4) < 0.01 * V4[0]  # bound at T_s = 4 ms: 1 % of V(0)
    # at 1 ms the rise is not smaller (measured 2.1e-3 against 6.8e-4 J at 4 ms): it is not
    # the sampling alone (resolver and velocity quantisation, Euler-integrated adaptation
    # contribute); it stays within the same bound
    V1 = _motion_V("servo.period_s=0.001", "servo.compute_time_s=0.0002")
    assert V1[-1] < 0.25 * V1[0]
    assert _max_rise(V1) < 0.01 * V1[0]


def test_transition_law_lyapunov_function_falls_through_the_transition():
    # V = 1/2 e_v^T M e_v while the transition law runs (impacts only lower it).
    for speed in ("low", "high"):
        _, tel, _ = run("wall-transition", None, "plant.wall.zeta_m=0.005", f'task.speed="{speed}"')
        tick = tel["/servo/tick"]
        rows = np.flatnonzero(tick["law"] == 1)
        assert rows.size >= 3
        V = _ev_energy(tick, rows)
        assert V[-1] < 0.8 * V[0]
        assert _max_rise(V) < 0.02 * V[0]  # bound: 2 % of V at the impact


def test_hybrid_law_lyapunov_function_does_not_grow_in_steady_contact():
    # V = 1/2 e_v^T M e_v + 1/2 beta_f e_vfn^2 + 1/2 xi_tilde^2 / gamma_f, finishing
    # mode 2 (xi = 1.2 from xi_0 = 0.3), from 0.5 s after the constrained law starts.
    _, tel, cfg = run("finishing-mode-2")
    tick = tel["/servo/tick"]
    rows = np.flatnonzero(tick["law"] == 2)
    rows = rows[tick["t_ns"][rows] >= tick["t_ns"][rows[0]] + 0.5e9]
    bf, gf = cfg.servo.force_integral_gain, cfg.servo.gamma_f
    V = (_ev_energy(tick, rows) + 0.5 * bf * tick["e_vfn"][rows] ** 2
         + 0.5 * (1.2 - tick["xi_hat"][rows]) ** 2 / gf)
    assert V[-1] < 0.1 * V[0]
    assert _max_rise(V) < 0.001 * V[0]  # bound: 0.1 % of V at the start of the stretch


def _cycle_errors(experiment: str) -> tuple[list[float], np.ndarray]:
    _, tel, _ = run(experiment)
    tick = tel["/servo/tick"]
    e = np.hypot(tick["q1"] - tick["q1_d"], tick["q2"] - tick["q2_d"])
    per_cycle = [float(np.sqrt(np.mean(e[tick["cycle"] == c] ** 2))) for c in range(8)]
    beta = np.array([tick[f"beta{i}"][-1] for i in (1, 2, 3)])
    return per_cycle, beta


@pytest.mark.parametrize("motion", [1, 2])
@pytest.mark.slow
def test_adaptive_control_learns_free_motion(motion):
    adaptive, _ = _cycle_errors(f"free-motion-{motion}")
    exact, _ = _cycle_errors(f"free-motion-{motion}-ct-exact")
    uncertain, _ = _cycle_errors(f"free-motion-{motion}-ct-uncertain")
    assert np.all(np.diff(adaptive) < 0)  # falls cycle by cycle
    assert adaptive[-1] <= 2.0 * exact[-1]
    assert uncertain[-1] > 1.5 * adaptive[-1] and uncertain[-1] > 2.0 * exact[-1]


@pytest.mark.parametrize("xi0,gamma_f", [(0.3, 0.1), (0.3, 0.3), (1.2, 0.1), (1.2, 0.3)])
def test_xi_hat_converges_in_finishing_mode_2(xi0, gamma_f):
    s, _, _ = run("finishing-mode-2", None, f"servo.xi0={xi0}", f"servo.gamma_f={gamma_f}")
    assert s["xi_true"] == 1.2
    assert abs(s["xi_hat_final"] - 1.2) <= 0.1 * 1.2


def test_xi_adaptation_improves_tangential_tracking():
    on, _, _ = run("finishing-mode-2")
    off, _, _ = run("finishing-mode-2", None, "servo.adapt_xi=false")
    assert on["tangential_error_rms_m"] < 0.5 * off["tangential_error_rms_m"]


@pytest.mark.parametrize("xi0,gamma_f", [(0.3, 0.1), (0.3, 0.3), (1.2, 0.1), (1.2, 0.3)])
def test_xi_hat_converges_on_the_cylinder(xi0, gamma_f):
    # steel, xi = 0.2, 30 N; the bias left is the joints' friction (next test)
    s, _, _ = run("cylinder-following", None, f"servo.xi0={xi0}", f"servo.gamma_f={gamma_f}")
    assert s["xi_true"] == 0.2
    assert abs(s["xi_hat_final"] - 0.2) <= 0.1 * 0.2
    assert s["rebounds"] <= 1


@pytest.mark.slow
def test_xi_hat_bias_on_the_cylinder_is_the_joint_friction():
    # the adaptation also absorbs the joints' friction, which resists travel like the
    # surface's: without it the bias goes (measured 0.2156 with it, 0.1980 without)
    rough, _, _ = run("cylinder-following")
    smooth, _, _ = run("cylinder-following", None, *FRICTIONLESS)
    assert rough["xi_hat_final"] - 0.2 > 0.01
    assert abs(smooth["xi_hat_final"] - 0.2) <= 0.02 * 0.2


@pytest.mark.parametrize("force", [20.0, 40.0])
def test_cylinder_following_regulates_the_normal_force(force):
    s, _, _ = run("cylinder-following", None, f"task.force_N={force}")
    assert s["force_error_rms_N"] < 0.05 * force
    assert s["rebounds"] <= 1  # one lift-off while grazing the surface before A


def test_xi_adaptation_improves_tangential_tracking_on_the_cylinder():
    on, _, _ = run("cylinder-following")
    off, _, _ = run("cylinder-following", None, "servo.adapt_xi=false")
    assert on["tangential_error_rms_m"] < 0.5 * off["tangential_error_rms_m"]


@pytest.mark.parametrize("xi0,gamma_f", [(0.3, 0.1), (0.3, 0.3), (1.2, 0.1), (1.2, 0.3)])
def test_xi_hat_converges_in_finishing_mode_1(xi0, gamma_f):
    s, _, _ = run("finishing-mode-1", None, f"servo.xi0={xi0}", f"servo.gamma_f={gamma_f}")
    assert s["xi_true"] == 0.8
    assert abs(s["xi_hat_final"] - 0.8) <= 0.1 * 0.8
    assert s["rebounds"] == 0


@pytest.mark.slow
def test_xi_adaptation_improves_tangential_tracking_in_finishing_mode_1():
    on, _, _ = run("finishing-mode-1")
    off, _, _ = run("finishing-mode-1", None, "servo.adapt_xi=false")
    assert on["tangential_error_rms_m"] < 0.9 * off["tangential_error_rms_m"]


@pytest.mark.slow
def test_the_tangential_force_coupling_decides_whether_the_force_loop_flutters():
    # docs/control.md, "Travel direction": stable where the tangential force's inertial
    # coupling into the normal, F_t^T H n, is positive; the same law, signs and gains
    # flutter where it is negative (mode 1 fed along +y, the cylinder counter-clockwise).
    # (the flutter's force peaks can pass the sensor's 180 N safety limit, whose interlock
    # would end the run: the study lifts it to watch the flutter)
    lift = "force_dsp.safety_limit_N=1000.0"
    mode1_plus_y, _, _ = run("finishing-mode-1", None, "task.wall.reverse=false", lift)
    ccw, _, _ = run("cylinder-following", None, "task.cylinder.reverse=false", lift)
    assert mode1_plus_y["rebounds"] > 10 and ccw["rebounds"] > 10


def _excitation(experiment: str) -> np.ndarray:
    """Eigenvalues of G^1/2 (integral over one cycle of Y^T F_v^-1 Y dt) G^1/2 on the
    planned path: with e_v quasi-static (F_v e_v = Y beta_tilde), how fast the adaptation
    removes a parameter error along each direction per cycle."""
    cfg = load_config([CONFIG_DIR / "experiments" / f"{experiment}.toml"], ["task.cycles=1"])
    tr = generate(cfg)
    fv_inv = np.diag(1.0 / np.array(cfg.servo.fv))
    W = np.zeros((3, 3))
    for k in range(len(tr)):
        Y = regressor(tr.q[k], tr.qd[k], tr.qd[k], tr.qdd[k])
        W += Y.T @ fv_inv @ Y * tr.period
    g = np.sqrt(np.diag(cfg.servo.adaptation_gain))
    return np.linalg.eigvalsh(g @ W @ g)


def test_motion_2_is_the_more_exciting_path():
    # docs/model.md: the circle is persistently exciting; per cycle its weakest direction is
    # excited more than motion 1's (measured 0.53 against 0.30)
    assert _excitation("free-motion-2")[0] > 1.5 * _excitation("free-motion-1")[0]


def _relative_errors(*overrides: str) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for motion in (1, 2):
        _, tel, _ = run(f"free-motion-{motion}", None, *overrides)
        beta = np.array([tel["/servo/tick"][f"beta{i}"][-1] for i in (1, 2, 3)])
        out.append(np.abs(beta - BETA) / BETA)
    return out[0], out[1]


@pytest.mark.slow
def test_parameter_estimates_converge_better_on_motion_2():
    # after 8 cycles, relative errors of (p1, p2, p3): motion 1 (3.3, 22.4, 10.7) %,
    # motion 2 (5.5, 14.3, 11.4) %; without joint friction (2.1, 17.5, 23.6) % against
    # (2.5, 11.3, 5.7) %. p1 is not better on the circle (docs/control.md).
    m1, m2 = _relative_errors()
    assert np.sqrt(np.mean(m2**2)) < 0.8 * np.sqrt(np.mean(m1**2))
    assert m2[1] < m1[1]
    f1, f2 = _relative_errors(*FRICTIONLESS)
    assert f2[1] < 0.8 * f1[1] and f2[2] < 0.5 * f1[2]
