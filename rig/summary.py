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

from rig.observed import ReboundCounter
from shared.arm import forward_kinematics, tip_positions
from shared.config import RigConfig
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


def filter_delay_s(cfg: RigConfig) -> float | None:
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


def _reports(cfg: RigConfig, name: str) -> bool:
    """Whether the run's control law reports the estimate `name` (its /servo/tick column
    holds 0 if not); True if the law cannot be loaded here (an old log)."""
    from servo_dsp.law_api import ServoLaw

    try:
        cls = load_class("servo.law", cfg.servo.law, ServoLaw)
    except (PluginError, KeyError):
        return True
    return name in cls.telemetry


def publish_period_s(cfg: RigConfig) -> float:
    """How often the force DSP publishes a record: each sample, each block, or each tick."""
    d = cfg.force_dsp
    if d.sync_with_servo:
        return cfg.servo.period_s
    n = d.block_length if d.filter == "block" else 1
    return n / d.rate_hz


def expected_delays_s(cfg: RigConfig) -> dict:
    """The delay ranges this config's mechanics give (docs/metrics.md derives them).

    sample: a record published p_f after its newest sample waits up to one poll period
    for the host, is written forward_time later and is read at the next tick; the tick's
    output leaves dt after. Mode 1 samples at the tick itself, one tick before it is used.
    switching (lower bound, and the bound if the first sample after the touch already
    crosses the threshold): the same chain plus up to one publish period and one tick."""
    T = cfg.servo.period_s
    dt = cfg.servo.compute_time_s
    pf = cfg.force_dsp.compute_time_s
    poll, fwd = cfg.host.poll_period_s, cfg.host.forward_time_s
    pub = publish_period_s(cfg)
    if cfg.force_dsp.sync_with_servo:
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


# What the summary reads, in the order summarize() feeds a finished run's messages: the
# events first, so the truth rows the force transient needs are known as they come.
TOPICS = ("/plant/events", "/servo/events", "/servo/tick", "/plant/truth")


def summarize(cfg: RigConfig, messages: dict, facts: dict) -> dict:
    """The summary.json object of a run's messages by topic (a run read back from its
    log, or one whose runner kept its messages)."""
    s = Summarizer(cfg)
    for topic in TOPICS:
        for t_ns, msg in messages.get(topic, []):
            s.add(topic, t_ns, msg)
    return s.summary(facts)


class _Floats:
    """A growing float64 column (8 bytes a value, no Python object each)."""

    def __init__(self) -> None:
        self._a = np.empty(256)
        self.n = 0

    def extend(self, x: np.ndarray) -> None:
        if self.n + x.size > self._a.size:
            grown = np.empty(max(2 * self._a.size, self.n + x.size))
            grown[:self.n] = self._a[:self.n]
            self._a = grown
        self._a[self.n:self.n + x.size] = x
        self.n += x.size

    def values(self) -> np.ndarray:
        return self._a[:self.n]


# The /servo/tick columns the summary reads.
_TICK_FIELDS = ("k", "t_ns", "out_ns", "law", "phase", "cycle", "q1", "q2", "q1_d", "q2_d",
                "f_n", "f_nd", "sample_ns", "xi_hat", "beta1", "beta2", "beta3", "fault")


class Summarizer:
    """summary.json's figures accumulated as the telemetry arrives (Summarizer.add, in
    each topic's order; topics may interleave), so a run's memory does not grow with its
    simulated time: it keeps no message. What it holds, and what bounds it:
    - per tick: counts, firsts, lasts, extrema, and the sample delays as a histogram
      (one entry per distinct delay in ns: a few under the lock-step clocks);
    - per task cycle: its time window, rebound count and peak force read; the joint
      angles of the cycle under way (four float64 a tick), its tracking errors summed
      when it ends;
    - per constrained tick: its force error and joint angles (five float64: the errors'
      L2 norms and RMS sum them in one pass at the end, as numpy always did, so the
      figures stay bit-identical), and until the truth covers its instant, its time;
    - the plant's truth only where the force transient (first touch to the end of the
      first contact segment, decided within the first cycle: the plan repeats every
      cycle) and the constrained ticks still waiting for it need it;
    - the steady-contact force reads of the 30-40 Hz noise (one contact segment)."""

    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        self.T = cfg.servo.period_s
        self.f_nd = cfg.task.force_N
        a = cfg.plant.arm
        self.l1, self.l2 = a.l1, a.l2
        self.coords = (SurfaceCoords(cfg) if cfg.plant.contact.surface != "none"
                       else None)
        # events
        self.touches = 0
        self.first_touch_s: float | None = None
        self.losses: list[int] = []
        self.impacts = 0
        # ticks
        self.n_ticks = 0
        self.switch_s: float | None = None
        self.delays: dict[int, int] = {}  # out_ns - sample_ns -> how many ticks
        self.read_peak: np.float64 | None = None
        self.faults: set[int] = set()
        self.last: dict[str, np.ndarray] = {}
        # per cycle: [cycle, t0_ns, t_leave_ns or None, last t_ns, rebounds read, peak read]
        self.cycles: list[list] = []
        self._reads: ReboundCounter | None = None
        # the cycle under way's q1, q2, q1_d, q2_d
        self._track: list[list[np.ndarray]] = [[], [], [], []]
        self.track_l2: list[list[float]] = [[], [], []]
        self._summed = False
        # the first contact segment: 0 none yet, 1 in it, 2 ended at seg_end_ns
        self._contact = 0
        self._last_t_ns: np.int64 | None = None
        self.seg_end_ns: np.int64 | None = None
        # the force transient's truth rows (t in s, f_n), while the window may need them
        self._rise_open = self.f_nd > 0
        self._rise_t: list[np.ndarray] = []
        self._rise_f: list[np.ndarray] = []
        # constrained ticks
        self.n_cons = 0
        self._e = _Floats()  # force error, and the joints (q1, q2, q1_d, q2_d)
        self._cons_q = (_Floats(), _Floats(), _Floats(), _Floats())
        self._pend_t = np.zeros(0, np.int64)  # constrained ticks the truth has not reached
        self._pend_fnd = np.zeros(0)
        self._noise_thr: np.float64 | None = None
        self._noise = 0  # 0 not started, 1 collecting, 2 done
        self._steady: list[np.ndarray] = []
        # truth
        self.truth_seen = False
        self.true_peak: np.float64 | None = None
        self._truth_t = np.zeros(0, np.int64)  # from the newest tick's time on, and the last
        self._truth_f = np.zeros(0)

    def add(self, topic: str, t_ns: int, msg: dict) -> None:
        """One logged message (any topic; those the summary does not read are ignored)."""
        if topic == "/servo/tick":
            self._ticks({k: np.atleast_1d(np.asarray(msg[k])) for k in _TICK_FIELDS
                         if k in msg})
        elif topic == "/plant/truth":
            self._truth(np.atleast_1d(np.asarray(msg["t_ns"])),
                        np.atleast_1d(np.asarray(msg["f_n"])).astype(float))
        elif topic == "/plant/events":
            if msg["kind"] == "touch":
                self.touches += 1
                if self.first_touch_s is None:
                    self.first_touch_s = msg["t_ns"] * 1e-9
                    self._trim_rise()
            elif msg["kind"] == "loss":
                self.losses.append(msg["t_ns"])
        elif topic == "/servo/events":
            if msg["kind"] == "law" and msg["detail"] == "transition":
                self.impacts += 1

    # --- ticks -------------------------------------------------------------------------

    def _ticks(self, b: dict[str, np.ndarray]) -> None:
        n = b["k"].size
        if n == 0:
            return
        self.n_ticks += n
        law, t_ns, out_ns, f_n = b["law"], b["t_ns"], b["out_ns"], b["f_n"]
        if self.switch_s is None:
            trans = np.flatnonzero(law == TRANSITION)
            if trans.size:
                self.switch_s = float((out_ns * 1e-9)[trans[0]])
        valid = b["sample_ns"] >= 0
        values, counts = np.unique(out_ns[valid] - b["sample_ns"][valid], return_counts=True)
        for v, c in zip(values.tolist(), counts.tolist(), strict=True):
            self.delays[v] = self.delays.get(v, 0) + c
        m = np.max(f_n.astype(float))
        self.read_peak = m if self.read_peak is None else np.maximum(self.read_peak, m)
        self.faults.update(int(x) for x in np.unique(b["fault"]) if x)
        self.last = b
        self._cycles(b)
        self._first_contact_segment(b["phase"], t_ns)
        self._constrained(b, law == CONSTRAINED)
        self._last_t_ns = t_ns[-1]
        self._trim_truth()

    def _cycles(self, b: dict[str, np.ndarray]) -> None:
        """Each cycle's window (its first tick to its planned lift-off, the first LEAVE
        tick), the rebounds read in it, the peak force read in the cycle, and its
        tracking errors."""
        cycle, phase, t_ns, f_n = b["cycle"], b["phase"], b["t_ns"], b["f_n"]
        joints = (b["q1"], b["q2"], b["q1_d"], b["q2_d"])
        starts = [0, *(np.flatnonzero(np.diff(cycle)) + 1).tolist(), cycle.size]
        for i, j in zip(starts[:-1], starts[1:], strict=True):
            c = int(cycle[i])
            if not self.cycles or self.cycles[-1][0] != c:
                self._end_cycle()
                self.cycles.append([c, t_ns[i], None, None, 0, None])
                self._reads = ReboundCounter()
            cur = self.cycles[-1]
            if cur[2] is None:
                leave = np.flatnonzero(phase[i:j] == LEAVE)
                if leave.size:
                    cur[2] = t_ns[i + leave[0]]
                    self._reads.feed(f_n[i:i + leave[0]])
                else:
                    self._reads.feed(f_n[i:j])
                cur[4] = self._reads.rebounds
            cur[3] = t_ns[j - 1]
            m = np.max(f_n[i:j].astype(float))
            cur[5] = m if cur[5] is None else np.maximum(cur[5], m)
            for col, x in zip(self._track, joints, strict=True):
                col.append(x[i:j])

    def _end_cycle(self) -> None:
        """The tracking errors' L2 norms of the cycle that ended (tracking_error_l2)."""
        if not self.cycles:
            return
        q1, q2, q1_d, q2_d = (np.concatenate(col) for col in self._track)
        l2s = cycle_tracking_l2(self.cfg, q1, q2, q1_d, q2_d)
        for out, v in zip(self.track_l2, l2s, strict=True):
            out.append(v)
        for col in self._track:
            col.clear()

    def _first_contact_segment(self, phase: np.ndarray, t_ns: np.ndarray) -> None:
        """Where the plan's first run of CONTACT ticks ends (the force transient's
        window closes a tick after it)."""
        if self._contact == 2:
            return
        contact = phase == CONTACT
        if self._contact == 0:
            if not contact.any():
                if self.cycles and self.cycles[-1][0] > self.cycles[0][0]:
                    self._rise_open = False  # a whole cycle without one: the plan has none
                    self._trim_rise()
                return
            self._contact = 1
            contact[:np.argmax(contact)] = True
        off = np.flatnonzero(~contact)
        if off.size:
            self.seg_end_ns = t_ns[off[0] - 1] if off[0] else self._last_t_ns
            self._contact = 2
            self._trim_rise()

    def _constrained(self, b: dict[str, np.ndarray], cons: np.ndarray) -> None:
        if not cons.any():
            if self._noise == 1:
                self._noise = 2
            return
        idx = np.flatnonzero(cons)
        t = b["t_ns"][idx]
        self.n_cons += idx.size
        self._pend_t = np.concatenate((self._pend_t, t))
        self._pend_fnd = np.concatenate((self._pend_fnd, b["f_nd"][idx]))
        self._resolve()
        if self.coords is not None:  # their normal and tangential errors: at the end
            for col, key in zip(self._cons_q, ("q1", "q2", "q1_d", "q2_d"), strict=True):
                col.extend(b[key][idx])
        # steady contact: the first unbroken run of constrained ticks from 0.5 s after
        # the first one
        if self._noise == 2:
            return
        if self._noise_thr is None:
            self._noise_thr = t[0] + 0.5e9
        f_n = b["f_n"]
        i = 0
        if self._noise == 0:
            later = np.flatnonzero(cons & (b["t_ns"] >= self._noise_thr))
            if not later.size:
                return
            i, self._noise = int(later[0]), 1
        off = np.flatnonzero(~cons[i:])
        if off.size:
            self._steady.append(f_n[i:i + off[0]])
            self._noise = 2
        else:
            self._steady.append(f_n[i:])

    # --- truth -------------------------------------------------------------------------

    def _truth(self, t_ns: np.ndarray, f_n: np.ndarray) -> None:
        if t_ns.size == 0:
            return
        self.truth_seen = True
        m = np.max(f_n)
        self.true_peak = m if self.true_peak is None else np.maximum(self.true_peak, m)
        if self._rise_open:
            t_s = t_ns * 1e-9
            keep = self._in_rise_window(t_s)
            if keep.any():
                self._rise_t.append(t_s[keep])
                self._rise_f.append(f_n[keep])
        if (not self._pend_t.size and self._last_t_ns is not None
                and t_ns[-1] < self._last_t_ns):
            # older than the newest tick: no tick to come needs it, but its last sample
            self._truth_t, self._truth_f = t_ns[-1:], f_n[-1:]
            return
        self._truth_t = np.concatenate((self._truth_t, t_ns))
        self._truth_f = np.concatenate((self._truth_f, f_n))
        self._resolve()
        self._trim_truth()

    def _in_rise_window(self, t_s: np.ndarray) -> np.ndarray:
        keep = np.ones(t_s.size, bool)
        if self.first_touch_s is not None:
            keep &= t_s >= self.first_touch_s
        if self.seg_end_ns is not None:
            keep &= t_s <= self.seg_end_ns * 1e-9 + self.T
        return keep

    def _trim_rise(self) -> None:
        if not self._rise_open:
            self._rise_t, self._rise_f = [], []
            return
        if self._rise_t:
            t, f = np.concatenate(self._rise_t), np.concatenate(self._rise_f)
            keep = self._in_rise_window(t)
            self._rise_t, self._rise_f = [t[keep]], [f[keep]]

    def _resolve(self) -> None:
        """The true force at each waiting constrained tick: the first truth sample at or
        after its instant (np.searchsorted), once the truth has reached it."""
        if not self._pend_t.size or not self._truth_t.size:
            return
        idx = np.searchsorted(self._truth_t, self._pend_t)
        done = int(np.searchsorted(idx, self._truth_t.size))  # idx is sorted
        if done:
            self._e.extend(self._truth_f[idx[:done]] - self._pend_fnd[:done])
            self._pend_t, self._pend_fnd = self._pend_t[done:], self._pend_fnd[done:]

    def _trim_truth(self) -> None:
        """Keep the truth from the newest tick's instant on (no later tick can need an
        earlier sample), and its last sample (a tick after every sample takes it)."""
        if self._last_t_ns is None or self._truth_t.size <= 1:
            return
        cut = min(int(np.searchsorted(self._truth_t, self._last_t_ns)),
                  self._truth_t.size - 1)
        if self._pend_t.size:
            cut = min(cut, int(np.searchsorted(self._truth_t, self._pend_t[0])))
        if cut:
            self._truth_t, self._truth_f = self._truth_t[cut:], self._truth_f[cut:]

    # --- the summary -------------------------------------------------------------------

    def _position_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """The tip's normal and tangential errors at each constrained tick (none without
        a surface), one tick at a time as the summary always computed them."""
        coords, l1, l2 = self.coords, self.l1, self.l2
        en, et = [], []
        if coords is not None:
            q1, q2, q1_d, q2_d = (c.values() for c in self._cons_q)
            for i in range(q1.size):
                q = np.array([q1[i], q2[i]])
                qdes = np.array([q1_d[i], q2_d[i]])
                dp = forward_kinematics(q, l1, l2) - forward_kinematics(qdes, l1, l2)
                if coords.kind == "cylinder":
                    r = forward_kinematics(q, l1, l2) - coords.c
                    n = r / np.linalg.norm(r)
                    tv = np.array([-n[1], n[0]])
                else:
                    n, tv = coords.n, coords.t
                en.append(n @ dp)
                et.append(tv @ dp)
        return np.asarray(en, dtype=float), np.asarray(et, dtype=float)

    def _sample_delay(self) -> dict | None:
        if not self.delays:
            return None
        values = sorted(self.delays)
        n = sum(self.delays.values())
        mid = []  # the middle one or two of the sorted delays, as np.median takes them
        seen = 0
        for v in values:
            c = self.delays[v]
            for pos in sorted({(n - 1) // 2, n // 2}):
                if seen <= pos < seen + c:
                    mid.append(v)
            seen += c
        return {"min": float(np.min(np.array([values[0]]) * 1e-9)),
                "p50": float(np.median(np.array(mid) * 1e-9)),
                "max": float(np.max(np.array([values[-1]]) * 1e-9))}

    def summary(self, facts: dict) -> dict:
        """The summary.json object, with the run's facts (times, memory, counters)."""
        if not self.n_ticks:
            raise KeyError("/servo/tick")
        cfg, T, f_nd = self.cfg, self.T, self.f_nd
        if not self._summed:  # the last cycle's tracking errors
            self._summed = True
            self._end_cycle()
        first_contact = self.first_touch_s

        # rebounds: losses before each cycle's planned lift-off; observed: from the force
        # the servo read, over the same windows, and per cycle (the thesis's records run
        # several cycles, and a controller whose state carries over, the adaptive
        # estimates, can do worse from one to the next)
        rebounds = 0
        for _, t0, t_leave, t_last, _, _ in self.cycles:
            t_leave = t_leave if t_leave is not None else t_last + 1
            rebounds += sum(1 for t in self.losses if t0 <= t < t_leave)
        observed_per_cycle = [c[4] for c in self.cycles]

        peak = float(self.true_peak) if self.true_peak is not None else 0.0
        rise = overshoot = None
        if first_contact is not None and f_nd > 0 and self._contact and self._rise_t:
            seg_end = self.seg_end_ns if self.seg_end_ns is not None else self._last_t_ns
            t_truth, fn_true = np.concatenate(self._rise_t), np.concatenate(self._rise_f)
            sel = (t_truth >= first_contact) & (t_truth <= seg_end * 1e-9 + T)
            ts, fs = t_truth[sel], fn_true[sel]
            i10 = np.flatnonzero(fs >= 0.1 * f_nd)
            i90 = np.flatnonzero(fs >= 0.9 * f_nd)
            if i10.size and i90.size:
                rise = float(ts[i90[0]] - ts[i10[0]])
            if fs.size:
                overshoot = float(100.0 * (np.max(fs) - f_nd) / f_nd)

        force_l2 = force_rms = n_rms = t_rms = None
        noise = None
        if self.n_cons and self.truth_seen:
            if self._pend_t.size:  # after the last truth sample: it (np.clip's last index)
                self._e.extend(self._truth_f[-1] - self._pend_fnd)
                self._pend_t, self._pend_fnd = self._pend_t[:0], self._pend_fnd[:0]
            e = self._e.values()
            force_l2 = float(math.sqrt(np.sum(e**2) * T))
            force_rms = float(math.sqrt(np.mean(e**2)))
            en, et = self._position_errors()
            n_rms = float(math.sqrt(np.mean(np.square(en)))) if en.size else None
            t_rms = float(math.sqrt(np.mean(np.square(et)))) if et.size else None
            if self._steady:
                noise = band_rms(np.concatenate(self._steady), 1.0 / T, 30.0, 40.0)

        last = self.last
        sim, wall = facts["sim_time_s"], facts["wall_time_s"]
        return {
            "experiment": cfg.run.experiment, "mode": cfg.mode.number,
            "control": cfg.servo.control, "law": cfg.servo.law,
            "clock": cfg.run.clock,
            "zeta_m": cfg.plant.wall.zeta_m, "seed": cfg.run.seed,
            "sim_time_s": sim, "wall_time_s": wall, "startup_s": facts.get("startup_s"),
            "realtime_factor": sim / wall if wall > 0 else None,
            "first_contact_s": first_contact, "switch_s": self.switch_s,
            "switching_delay_s": (self.switch_s - first_contact
                                  if self.switch_s is not None and first_contact is not None
                                  else None),
            "sample_delay_s": self._sample_delay(),
            "filter_delay_s": filter_delay_s(cfg),
            "expected": expected_delays_s(cfg),
            "peak_normal_force_N": peak, "rebounds": rebounds,
            "observed_peak_normal_force_N": float(self.read_peak),
            "observed_rebounds": sum(observed_per_cycle),
            "observed_rebounds_per_cycle": observed_per_cycle,
            "observed_peak_per_cycle_N": [float(c[5]) for c in self.cycles],
            "force_rise_time_s": rise, "force_overshoot_pct": overshoot,
            "force_error_l2": force_l2, "force_error_rms_N": force_rms,
            "normal_error_rms_m": n_rms, "tangential_error_rms_m": t_rms,
            "xi_true": xi_true(cfg),
            "xi_hat_final": float(last["xi_hat"][-1]) if _reports(cfg, "xi_hat") else None,
            "beta_hat_final": ([float(last[f"beta{i}"][-1]) for i in (1, 2, 3)]
                               if _reports(cfg, "beta1") else None),
            "noise_30_40Hz_N": noise,
            "deadline_misses": facts.get("deadline_misses", {}),
            "lateness_s": facts.get("lateness_s"),
            "stall_threshold_s": (cfg.wall.stall_threshold_s if cfg.run.clock == "wall"
                                  else None),
            "stalls": facts.get("stalls"),
            "machine": facts.get("machine"),
            "lost_records": facts.get("lost_records", 0),
            "dropped_samples": facts.get("dropped_samples", 0),
            "stale_reads": {"force_field": (facts.get("counters") or {}).get(
                                "stale_field_reads", 0),
                            "resolver": facts.get("stale_resolver_reads", 0)},
            "saturated_ticks": (facts.get("counters") or {}).get("saturated_ticks", 0),
            "faults": [{"code": f, "name": FAULT_NAMES[f]} for f in sorted(self.faults)],
            "impacts_detected": self.impacts,
            "torque_saturated_steps": facts.get("saturated_steps"),
            "peak_rss_mb": facts.get("peak_rss_mb"),
            "pss_mb": facts.get("pss_mb"),
            "rig_pss_mb": (sum(v for v in facts["pss_mb"].values() if v is not None)
                           if facts.get("pss_mb") else None),
            "touches": self.touches,
            "tracking_error_l2": {"tip_m": self.track_l2[0], "q1_rad": self.track_l2[1],
                                  "q2_rad": self.track_l2[2]},
        }


def cycle_tracking_l2(cfg: RigConfig, q1: np.ndarray, q2: np.ndarray, q1_d: np.ndarray,
                      q2_d: np.ndarray) -> tuple[float, float, float]:
    """One cycle's L2 norms sqrt(sum e^2 T_s) of the tracking error (resolver reading
    minus the servo's desired value, every tick): the tip's distance from its desired
    place (m s^1/2) and each joint's error (rad s^1/2), the thesis's free-motion tables."""
    a, T = cfg.plant.arm, cfg.servo.period_s
    e_tip = np.linalg.norm(tip_positions(q1, q2, a.l1, a.l2)
                           - tip_positions(q1_d, q2_d, a.l1, a.l2), axis=1)
    return tuple(math.sqrt(float(np.sum(e ** 2)) * T)
                 for e in (e_tip, q1 - q1_d, q2 - q2_d))


def tracking_error_l2(cfg: RigConfig, tick: dict) -> dict | None:
    """cycle_tracking_l2 of every task cycle of a run's ticks (the summary's
    tracking_error_l2, from the ticks themselves: a report of a partial log)."""
    if not tick:
        return None
    per = [cycle_tracking_l2(cfg, *(tick[f][tick["cycle"] == c]
                                    for f in ("q1", "q2", "q1_d", "q2_d")))
           for c in np.unique(tick["cycle"])]
    return {key: [p[i] for p in per] for i, key in enumerate(("tip_m", "q1_rad", "q2_rad"))}


def xi_true(cfg: RigConfig) -> float:
    """The plant's tangential force coefficient in its finishing mode (0: plain surface
    following, the friction coefficient)."""
    tool = cfg.plant.tool
    return {0: tool.friction_coefficient, 1: tool.grinding_coefficient_mode1,
            2: tool.grinding_coefficient_mode2}[tool.finishing_mode]


def law_title(cfg: RigConfig) -> str:
    """The law that ran, in words for titles and tables: the thesis's controller by its
    control (transition or direct) where there is a surface, by its motion law (adaptive
    or computed-torque) in free motion; a plug-in law by its import path."""
    servo = cfg.servo
    if not servo.law.startswith("servo_dsp."):
        return f"law {servo.law}"
    if cfg.plant.contact.surface == "none":
        return f"{servo.motion_law} control"
    return f"{servo.control} control"
