"""summary.json: the run's measurements (docs/metrics.md says what each means), computed from its
telemetry, so the same function serves an inline run, a multi-process run and a run read
back from its MCAP. SI units: seconds, newtons, metres.

Definitions that are ours (docs/metrics.md says why):
- rebounds: true contact losses (plant, with hysteresis) after a cycle's first touch and
  before its planned lift-off at B; observed_rebounds: the same window, counted from the
  force the servo read (rig.observed, as the thesis's records show it);
- constrained phase: the ticks the servo ran the constrained law;
- force rise time: from the true normal force first reaching 10 % of f_nd after the first
  touch to first reaching 90 %; overshoot: the peak over the first contact segment above
  f_nd, in percent;
- noise_30_40Hz_N: RMS of the 30-40 Hz band of the normal force the servo read, once per
  tick, over steady contact (constrained law, from 0.5 s after it started to its end).
"""

from __future__ import annotations

import math

import numpy as np

from rig.observed import observed_peak, observed_rebounds
from shared.arm import forward_kinematics
from shared.force_filter import FORCE_DSP, HOST, make_filter
from shared.plugins import PluginError, load_class
from shared.records import CONSTRAINED, CONTACT, FAULT_NAMES, LEAVE, TRANSITION
from shared.surface import SurfaceCoords


def concat(messages: dict, topic: str) -> dict[str, np.ndarray]:
    """One topic's batched messages joined field by field."""
    msgs = [m for _, m in messages.get(topic, [])]
    if not msgs:
        return {}
    keys = msgs[0].keys()
    return {k: np.concatenate([np.atleast_1d(np.asarray(m[k])) for m in msgs]) for k in keys}


def _stats(x: np.ndarray) -> dict | None:
    if x.size == 0:
        return None
    return {"min": float(np.min(x)), "p50": float(np.median(x)), "max": float(np.max(x))}


def filter_delay_s(cfg: dict) -> float | None:
    """Group delay of the filters this config runs, the force DSP's plus the host's, as
    each declares it (ForceFilter.group_delay_s: (n - 1)/2 sample periods of the built-in
    length-n averages, mode 5 at its full window); 0 with no filter, None if a filter does
    not say or cannot be loaded here."""
    total = 0.0
    for where in (FORCE_DSP, HOST):
        try:
            f = make_filter(cfg, where)
        except PluginError:
            return None
        if f is None:
            continue
        d = f.group_delay_s()
        if d is None:
            return None
        total += d
    return total


def _reports(cfg: dict, name: str) -> bool:
    """Whether the run's control law reports the estimate `name` (its /servo/tick column
    holds 0 if not); True if the law cannot be loaded here (an old log)."""
    from servo_dsp.law_api import ServoLaw

    try:
        cls = load_class("servo.law", cfg["servo"]["law"], ServoLaw)
    except (PluginError, KeyError):
        return True
    return name in cls.telemetry


def publish_period_s(cfg: dict) -> float:
    """How often the force DSP publishes a record: each sample, each block, or each tick."""
    d = cfg["force_dsp"]
    if d["sync_with_servo"]:
        return cfg["servo"]["period_s"]
    n = d["block_length"] if d["filter"] == "block" else 1
    return n / d["rate_hz"]


def expected_delays_s(cfg: dict) -> dict:
    """The delay ranges this config's mechanics give (docs/metrics.md derives them).

    sample: a record published p_f after its newest sample waits up to one poll period
    for the host, is written forward_time later and is read at the next tick; the tick's
    output leaves dt after. Mode 1 samples at the tick itself, one tick before it is used.
    switching (lower bound, and the bound if the first sample after the touch already
    crosses the threshold): the same chain plus up to one publish period and one tick."""
    T = cfg["servo"]["period_s"]
    dt = cfg["servo"]["compute_time_s"]
    pf = cfg["force_dsp"]["compute_time_s"]
    poll, fwd = cfg["host"]["poll_period_s"], cfg["host"]["forward_time_s"]
    pub = publish_period_s(cfg)
    if cfg["force_dsp"]["sync_with_servo"]:
        sample = [T + dt, T + dt]
        switch = [dt + pf + fwd, 2 * T + dt]
    else:
        sample = [dt + pf + fwd, dt + pf + poll + fwd + pub]
        switch = [dt + pf + fwd, dt + pf + poll + fwd + pub + T + (filter_delay_s(cfg) or 0.0)]
    return {"sample_delay_s": sample, "switching_delay_s": switch}


def band_rms(x: np.ndarray, rate: float, lo: float, hi: float) -> float:
    """RMS of x's content between lo and hi Hz (mean removed, periodogram)."""
    if x.size < 8:
        return float("nan")
    x = x - np.mean(x)
    spec = np.fft.rfft(x)
    f = np.fft.rfftfreq(x.size, 1.0 / rate)
    band = (f >= lo) & (f <= hi)
    power = 2.0 * np.sum(np.abs(spec[band]) ** 2) / x.size**2
    return float(math.sqrt(power))


def summarize(cfg: dict, messages: dict, facts: dict) -> dict:
    """The summary.json object."""
    tick = concat(messages, "/servo/tick")
    truth = concat(messages, "/plant/truth")
    events = [m for _, m in messages.get("/plant/events", [])]
    T = cfg["servo"]["period_s"]
    f_nd = cfg["task"]["force_N"]
    a = cfg["plant"]["arm"]
    l1, l2 = a["l1"], a["l2"]

    touches = [e["t_ns"] for e in events if e["kind"] == "touch"]
    losses = [e["t_ns"] for e in events if e["kind"] == "loss"]
    first_contact = touches[0] * 1e-9 if touches else None

    law = tick["law"]
    out_s = tick["out_ns"] * 1e-9
    trans = np.flatnonzero(law == TRANSITION)
    switch_s = float(out_s[trans[0]]) if trans.size else None
    valid = tick["sample_ns"] >= 0
    sample_delay = (tick["out_ns"][valid] - tick["sample_ns"][valid]) * 1e-9

    # rebounds: losses before each cycle's planned lift-off
    phase, cycle = tick["phase"], tick["cycle"]
    # (observed: from the force the servo read at each tick, over the same windows)
    # and per cycle: the thesis's records run several cycles, and a controller whose
    # state carries over (the adaptive estimates) can do worse from one to the next
    rebounds = 0
    observed_per_cycle: list[int] = []
    observed_peaks: list[float] = []
    for c in np.unique(cycle):
        rows = np.flatnonzero(cycle == c)
        leave = rows[phase[rows] == LEAVE]
        t0 = tick["t_ns"][rows[0]]
        t_leave = tick["t_ns"][leave[0]] if leave.size else tick["t_ns"][rows[-1]] + 1
        rebounds += sum(1 for t in losses if t0 <= t < t_leave)
        window = rows[tick["t_ns"][rows] < t_leave]
        observed_per_cycle.append(observed_rebounds(tick["f_n"][window]))
        observed_peaks.append(observed_peak(tick["f_n"][rows]))

    # force transient on the true normal force
    t_truth = truth["t_ns"] * 1e-9 if truth else np.zeros(0)
    fn_true = truth["f_n"].astype(float) if truth else np.zeros(0)
    peak = float(np.max(fn_true)) if fn_true.size else 0.0
    rise = overshoot = None
    contact_rows = np.flatnonzero(phase == CONTACT)
    if first_contact is not None and f_nd > 0 and contact_rows.size:
        seg_end = tick["t_ns"][contact_rows[np.argmax(np.diff(np.r_[contact_rows, -9]) != 1)]]
        sel = (t_truth >= first_contact) & (t_truth <= seg_end * 1e-9 + T)
        ts, fs = t_truth[sel], fn_true[sel]
        i10 = np.flatnonzero(fs >= 0.1 * f_nd)
        i90 = np.flatnonzero(fs >= 0.9 * f_nd)
        if i10.size and i90.size:
            rise = float(ts[i90[0]] - ts[i10[0]])
        if fs.size:
            overshoot = float(100.0 * (np.max(fs) - f_nd) / f_nd)

    # constrained-phase errors (true force at the tick times)
    cons = np.flatnonzero(law == CONSTRAINED)
    force_l2 = force_rms = n_rms = t_rms = None
    noise = None
    if cons.size and truth:
        idx = np.clip(np.searchsorted(truth["t_ns"], tick["t_ns"][cons]), 0, truth["t_ns"].size - 1)
        e = fn_true[idx] - tick["f_nd"][cons]
        force_l2 = float(math.sqrt(np.sum(e**2) * T))
        force_rms = float(math.sqrt(np.mean(e**2)))
        coords = SurfaceCoords(cfg) if cfg["plant"]["contact"]["surface"] != "none" else None
        en, et = [], []
        for i in cons:
            q = np.array([tick["q1"][i], tick["q2"][i]])
            qdes = np.array([tick["q1_d"][i], tick["q2_d"][i]])
            dp = forward_kinematics(q, l1, l2) - forward_kinematics(qdes, l1, l2)
            if coords is not None and coords.kind == "cylinder":
                r = forward_kinematics(q, l1, l2) - coords.c
                n = r / np.linalg.norm(r)
                t = np.array([-n[1], n[0]])
            elif coords is not None:
                n, t = coords.n, coords.t
            else:
                continue
            en.append(n @ dp)
            et.append(t @ dp)
        n_rms = float(math.sqrt(np.mean(np.square(en)))) if en else None
        t_rms = float(math.sqrt(np.mean(np.square(et)))) if et else None
        steady = cons[tick["t_ns"][cons] >= tick["t_ns"][cons[0]] + 0.5e9]
        # only the first contiguous run of constrained ticks after the settle time
        if steady.size:
            run_end = np.flatnonzero(np.diff(steady) != 1)
            steady = steady[: run_end[0] + 1] if run_end.size else steady
            noise = band_rms(tick["f_n"][steady], 1.0 / T, 30.0, 40.0)

    tool = cfg["plant"]["tool"]
    xi_true = {0: tool["friction_coefficient"], 1: tool["grinding_coefficient_mode1"],
               2: tool["grinding_coefficient_mode2"]}[tool["finishing_mode"]]
    sim, wall = facts["sim_time_s"], facts["wall_time_s"]
    faults = sorted({int(x) for x in tick["fault"] if x})
    return {
        "experiment": cfg["run"]["experiment"], "mode": cfg["mode"]["number"],
        "control": cfg["servo"]["control"], "law": cfg["servo"]["law"],
        "clock": cfg["run"]["clock"],
        "zeta_m": cfg["plant"]["wall"]["zeta_m"], "seed": cfg["run"]["seed"],
        "sim_time_s": sim, "wall_time_s": wall, "startup_s": facts.get("startup_s"),
        "realtime_factor": sim / wall if wall > 0 else None,
        "first_contact_s": first_contact, "switch_s": switch_s,
        "switching_delay_s": (switch_s - first_contact
                              if switch_s is not None and first_contact is not None else None),
        "sample_delay_s": _stats(sample_delay),
        "filter_delay_s": filter_delay_s(cfg),
        "expected": expected_delays_s(cfg),
        "peak_normal_force_N": peak, "rebounds": rebounds,
        "observed_peak_normal_force_N": observed_peak(tick["f_n"]),
        "observed_rebounds": sum(observed_per_cycle),
        "observed_rebounds_per_cycle": observed_per_cycle,
        "observed_peak_per_cycle_N": observed_peaks,
        "force_rise_time_s": rise, "force_overshoot_pct": overshoot,
        "force_error_l2": force_l2, "force_error_rms_N": force_rms,
        "normal_error_rms_m": n_rms, "tangential_error_rms_m": t_rms,
        "xi_true": xi_true,
        "xi_hat_final": float(tick["xi_hat"][-1]) if _reports(cfg, "xi_hat") else None,
        "beta_hat_final": ([float(tick[f"beta{i}"][-1]) for i in (1, 2, 3)]
                           if _reports(cfg, "beta1") else None),
        "noise_30_40Hz_N": noise,
        "deadline_misses": facts.get("deadline_misses", {}),
        "lateness_s": facts.get("lateness_s"),
        "lost_records": facts.get("lost_records", 0),
        "dropped_samples": facts.get("dropped_samples", 0),
        "stale_reads": {"force_field": (facts.get("counters") or {}).get("stale_field_reads", 0),
                        "resolver": facts.get("stale_resolver_reads", 0)},
        "saturated_ticks": (facts.get("counters") or {}).get("saturated_ticks", 0),
        "faults": [{"code": f, "name": FAULT_NAMES[f]} for f in faults],
        "impacts_detected": sum(1 for _, e in messages.get("/servo/events", [])
                                if e["kind"] == "law" and e["detail"] == "transition"),
        "torque_saturated_steps": facts.get("saturated_steps"),
        "peak_rss_mb": facts.get("peak_rss_mb"),
        "pss_mb": facts.get("pss_mb"),
        "rig_pss_mb": (sum(v for v in facts["pss_mb"].values() if v is not None)
                       if facts.get("pss_mb") else None),
        "touches": len(touches),
        "tracking_error_l2": tracking_error_l2(cfg, tick),
    }


def tracking_error_l2(cfg: dict, tick: dict) -> dict | None:
    """Per task cycle, the L2 norm sqrt(sum e^2 T_s) of the tracking error (resolver
    reading minus the servo's desired value, every tick of the cycle): the tip's distance
    from its desired place (m s^1/2) and each joint's error (rad s^1/2), the figures of
    the thesis's free-motion tables."""
    if not tick:
        return None
    a, T = cfg["plant"]["arm"], cfg["servo"]["period_s"]
    e1, e2 = tick["q1"] - tick["q1_d"], tick["q2"] - tick["q2_d"]

    def tip(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
        return np.column_stack((a["l1"] * np.cos(q1) + a["l2"] * np.cos(q1 + q2),
                                a["l1"] * np.sin(q1) + a["l2"] * np.sin(q1 + q2)))

    ep = np.linalg.norm(tip(tick["q1"], tick["q2"]) - tip(tick["q1_d"], tick["q2_d"]), axis=1)
    cycles = np.unique(tick["cycle"])

    def per_cycle(e: np.ndarray) -> list[float]:
        return [math.sqrt(float(np.sum(e[tick["cycle"] == c] ** 2)) * T) for c in cycles]

    return {"tip_m": per_cycle(ep), "q1_rad": per_cycle(e1), "q2_rad": per_cycle(e2)}


def law_title(cfg: dict) -> str:
    """The law that ran, in words for titles and tables: the thesis's controller by its
    control (transition or direct) where there is a surface, by its motion law (adaptive
    or computed-torque) in free motion; a plug-in law by its import path."""
    servo = cfg["servo"]
    if not servo["law"].startswith("servo_dsp."):
        return f"law {servo['law']}"
    if cfg["plant"]["contact"]["surface"] == "none":
        return f"{servo['motion_law']} control"
    return f"{servo['control']} control"
