"""The benchmark's pictures: the modes' normal-force transients overlaid at the touch,
and their spectra in steady contact (the 30-40 Hz band the thesis looks at shaded)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rig.bench import ModeResult, stalled  # noqa: E402

# Modes that behave alike (4 and 5 often do) stay visible on top of each other.
_STYLES = ("-", "--", "-.", ":", (0, (6, 2, 1, 2)))


def _label(r: ModeResult) -> str:
    if r.cfg.run.clock != "wall":
        return f"mode {r.mode} ({r.rate_hz:.0f} Hz)"
    flags = stalled(r)  # the machine's share in what the curve shows
    return (f"mode {r.mode} ({r.rate_hz:.0f} Hz; {sum(flags)} of {len(flags)} contacts "
            "stalled > a servo period)")


def _style(i: int) -> object:
    return _STYLES[i % len(_STYLES)]


def transients_figure(results: Sequence[ModeResult], f_nd: float) -> plt.Figure:
    """Median true normal force of each mode's contacts against time since the touch,
    with the spread (min-max over contacts) shaded."""
    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    for i, r in enumerate(results):
        t = r.contacts[0].transient_t * 1e3
        f = np.array([c.transient_f for c in r.contacts])
        line, = ax.plot(t, np.nanmedian(f, axis=0), lw=1.6, ls=_style(i), label=_label(r))
        ax.fill_between(t, np.nanmin(f, axis=0), np.nanmax(f, axis=0), color=line.get_color(),
                        alpha=0.12, lw=0)
    ax.axhline(f_nd, color="k", ls="--", lw=1, label=f"set point {f_nd:.0f} N")
    ax.axvline(0.0, color="0.5", ls=":", lw=1, label="true first touch")
    ax.set_xlabel("time since the true first touch [ms]")
    ax.set_ylabel("true normal force f_n [N]")
    ax.set_title(f"Normal-force transient at impact, median of {len(results[0].contacts)} "
                 "contacts per mode (shaded: min-max)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def spectra_figure(results: Sequence[ModeResult], rate_hz: float) -> plt.Figure:
    """Amplitude spectrum of the normal force the servo read (once per tick) over steady
    contact, averaged over each mode's contacts."""
    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    for i, r in enumerate(results):
        n = min(c.steady_f.size for c in r.contacts)
        if n < 16:
            continue
        amps = []
        for c in r.contacts:
            x = c.steady_f[:n] - np.mean(c.steady_f[:n])
            amps.append(2.0 * np.abs(np.fft.rfft(x * np.hanning(n))) / np.sum(np.hanning(n)))
        f = np.fft.rfftfreq(n, 1.0 / rate_hz)
        ax.semilogy(f[1:], np.mean(amps, axis=0)[1:], lw=1.2, ls=_style(i), label=_label(r))
    ax.axvspan(30.0, 40.0, color="orange", alpha=0.2, label="30-40 Hz band")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("amplitude of f_n as the servo read it [N]")
    ax.set_title("Normal-force spectrum in steady contact (Hann window, mean over contacts)")
    ax.set_xlim(0, rate_hz / 2)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def save_mode_plots(results: Sequence[ModeResult], out: Path) -> list[Path]:
    """Write transients.png and spectra.png into out; returns their paths."""
    cfg = results[0].cfg
    paths = []
    for name, fig in (("transients.png", transients_figure(results, cfg.task.force_N)),
                      ("spectra.png", spectra_figure(results, 1.0 / cfg.servo.period_s))):
        path = out / name
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def transition_figure(rows: Sequence[dict]) -> plt.Figure:
    """Peak force and rebounds against zeta, both controls and speeds, as the servo read
    them (the thesis's records); the true peak in faint lines beside them, a cross where
    the servo's interlock stopped the run. Rebounds: the first cycle's and the worst
    cycle's, since a controller can land worse cycle by cycle."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 6), layout="constrained")
    for speed, ls in (("low", "-"), ("high", "--")):
        for control, marker in (("transition", "o"), ("direct", "s")):
            rs = [r for r in rows if r["speed"] == speed and r["control"] == control]
            z = [r["zeta_m"] * 1e3 for r in rs]
            lab = f"{control}, {speed} speed"
            line, = a.plot(z, [r["observed_peak_normal_force_N"] for r in rs], ls=ls,
                           marker=marker, label=lab)
            color = line.get_color()
            a.plot(z, [r["peak_normal_force_N"] for r in rs], ls=ls, color=color,
                   alpha=0.3, label=f"{lab} (true)")
            stopped = [r for r in rs if r["fault"]]
            a.plot([r["zeta_m"] * 1e3 for r in stopped],
                   [r["observed_peak_normal_force_N"] for r in stopped], "x", color="k",
                   ms=10, label="_nolegend_")
            per = [r["observed_rebounds_per_cycle"] or [0] for r in rs]
            b.plot(z, [max(x) for x in per], ls=ls, marker=marker, color=color,
                   label=f"{lab}: worst cycle")
            b.plot(z, [x[0] for x in per], ls=":", marker=marker, mfc="none", color=color,
                   alpha=0.6, label=f"{lab}: first cycle")
    cycles = max((r.get("cycles", 1) for r in rows), default=1)
    a.set_xlabel("wall location uncertainty zeta [mm]")
    a.set_ylabel("peak normal force [N]")
    a.set_title(f"Peak normal force over {cycles} cycles (as read; faint: true; x: stopped)",
                fontsize=10)
    b.set_xlabel("wall location uncertainty zeta [mm]")
    b.set_ylabel("rebounds in one cycle [count]")
    b.set_yscale("symlog", linthresh=1.0)
    b.set_title("Rebounds a cycle (as read: force back to ~0 and up again)", fontsize=10)
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    return fig


def save_transition_plot(rows: Sequence[dict], out: Path) -> Path:
    path = out / "transition.png"
    fig = transition_figure(rows)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
