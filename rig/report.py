"""`rig report RUN`: the thesis's figure kinds as PNGs from a run's MCAP, and an index.html
that shows them beside the run's summary table. Everything is read back from the log (and
summary.json beside it), never from a live rig, so a report can be made of any old run.

Where each figure's data comes from is in docs/metrics.md ("The report"). The surfaces and
the arm come from the run's resolved config, which the recorder stores in the MCAP
(metadata record "rig.config"); a log written before that record existed gets its config
rebuilt from summary.json's experiment, mode, control, zeta and seed, and the report says
so on the page (flags such as --speed or --set are then lost).

Plotting uses matplotlib's object API (Figure, no pyplot state) on the Agg backend.
"""

from __future__ import annotations

import functools
import html
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402 - after the backend is chosen

from host.trajectory import generate  # noqa: E402
from rig.recorder import RunLogError, is_finished, read_run  # noqa: E402
from rig.summary import concat, law_title, tracking_error_l2, xi_true  # noqa: E402
from shared.arm import tip_positions  # noqa: E402
from shared.config import (  # noqa: E402
    CONFIG_DIR,
    ConfigError,
    RigConfig,
    config_from_log,
    load_config,
)
from shared.records import CONSTRAINED, TRANSITION  # noqa: E402

# the 30-40 Hz band the thesis saw on its force signal (docs/model.md)
BAND_HZ = (30.0, 40.0)
# the zoom around the first impact: this long before and after it
ZOOM_S = (0.05, 0.35)
# steady contact starts this long after the constrained law does (as rig.summary)
SETTLE_S = 0.5


class ReportError(Exception):
    """A RUN that cannot be reported on, worded as one line."""


@dataclass
class RunData:
    """One run as the figures need it: joined channels, config, summary."""

    cfg: RigConfig
    summary: dict | None
    tick: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    plant_events: list[dict]
    servo_events: list[dict]
    config_source: str  # "log", "log (without ...)" or "summary.json"
    partial: bool = False  # an unfinished log (its run was killed), read to its last chunk

    @property
    def title(self) -> str:
        """experiment, mode, the law that ran, zeta: the line every figure is titled with."""
        s = self.summary or {}
        run, cfg = self.cfg.run, self.cfg
        exp = s.get("experiment", run.experiment)
        mode = s.get("mode", cfg.mode.number)
        zeta = s.get("zeta_m", cfg.plant.wall.zeta_m)
        line = f"{exp}, mode {mode}, {law_title(cfg)}"
        if self.surface_kind == "wall":
            line += rf", $\zeta$ = {zeta * 1e3:.1f} mm"
        return line

    @property
    def surface_kind(self) -> str:
        return self.cfg.plant.contact.surface

    @property
    def period(self) -> float:
        return self.cfg.servo.period_s

    @functools.cached_property
    def t(self) -> np.ndarray:
        """Tick times, s."""
        return self.tick["t_ns"] * 1e-9

    @functools.cached_property
    def t_truth(self) -> np.ndarray:
        return self.truth["t_ns"] * 1e-9 if self.truth else np.zeros(0)

    @functools.cached_property
    def fn_true_at_ticks(self) -> np.ndarray:
        """The plant's true normal force at each tick time (as rig.summary takes it)."""
        if not self.truth:
            return np.zeros(self.t.size)
        idx = np.clip(np.searchsorted(self.truth["t_ns"], self.tick["t_ns"]), 0,
                      self.truth["t_ns"].size - 1)
        return self.truth["f_n"][idx].astype(float)

    def event_time(self, source: str, kind: str, detail: str | None = None) -> float | None:
        """The first event of a kind (and law detail), s, or None."""
        events = self.plant_events if source == "plant" else self.servo_events
        for e in events:
            if e["kind"] == kind and (detail is None or e.get("detail") == detail):
                return e["t_ns"] * 1e-9
        return None

    def tips(self, which: str) -> np.ndarray:
        """Tip positions (N, 2), m: "tick" (resolvers), "desired" (the servo's q_d, after
        trajectory modification) or "truth" (the plant, every step)."""
        if which == "truth":
            q1, q2 = self.truth["q1"].astype(float), self.truth["q2"].astype(float)
        elif which == "desired":
            q1, q2 = self.tick["q1_d"], self.tick["q2_d"]
        else:
            q1, q2 = self.tick["q1"], self.tick["q2"]
        a = self.cfg.plant.arm
        return tip_positions(q1, q2, a.l1, a.l2)

    @functools.cached_property
    def frames(self) -> tuple[np.ndarray, np.ndarray, tuple[str, str]]:
        """Per-tick (n, t) unit vectors (N, 2) each, and their names. The wall's are fixed;
        the cylinder's turn with the tip (as rig.summary takes them); with no workpiece the
        world axes x and y stand in."""
        p = self.tips("tick")
        if self.surface_kind == "cylinder":
            r = p - np.array(self.cfg.plant.cylinder.center_m)
            n = r / np.linalg.norm(r, axis=1)[:, None]
            return n, np.column_stack((-n[:, 1], n[:, 0])), ("normal", "tangential")
        if self.surface_kind == "wall":
            al = self.cfg.plant.wall.alpha_rad
            n = np.tile([-math.cos(al), -math.sin(al)], (p.shape[0], 1))
            t = np.tile([-math.sin(al), math.cos(al)], (p.shape[0], 1))
            return n, t, ("normal", "tangential")
        ones, zeros = np.ones(p.shape[0]), np.zeros(p.shape[0])
        return (np.column_stack((ones, zeros)), np.column_stack((zeros, ones)),
                ("x", "y"))

    @functools.cached_property
    def steady(self) -> np.ndarray:
        """Tick indices of steady contact: the constrained law from SETTLE_S after it
        started to the end of its first contiguous run (rig.summary's noise window)."""
        cons = np.flatnonzero(self.tick["law"] == CONSTRAINED)
        if not cons.size:
            return cons
        steady = cons[self.t[cons] >= self.t[cons[0]] + SETTLE_S]
        ends = np.flatnonzero(np.diff(steady) != 1)
        return steady[: ends[0] + 1] if ends.size else steady


# ---- loading -------------------------------------------------------------------------


def _rebuilt_config(summary: dict) -> RigConfig:
    """The config of a log without a config record, from what summary.json names."""
    files = []
    exp = CONFIG_DIR / "experiments" / f"{summary['experiment']}.toml"
    if exp.exists():
        files.append(exp)
    files.append(CONFIG_DIR / "modes" / f"mode{int(summary['mode'])}.toml")
    sets = [f'servo.control="{summary["control"]}"', f"plant.wall.zeta_m={summary['zeta_m']!r}",
            f"run.seed={int(summary['seed'])}"]
    return load_config(files, sets)


PARTIAL_NOTE = "A partial log: its run did not finish (the launcher was killed)"


def open_run(run: str | Path) -> tuple[Path, dict, RigConfig, dict | None, str, bool]:
    """(the log's path, its messages, the run's config, its summary.json or None, where
    the config came from: "log" or "summary.json", whether the log is partial) for RUN (a
    run folder or an .mcap file); ReportError in one line if any of it cannot be had. A
    log's config is read leniently (shared.config.config_from_log): the keys an older rig
    wrote that this one no longer has are named in the source, "log (without ...)"."""
    try:
        mcap, messages, stored = read_run(run)
    except RunLogError as e:
        raise ReportError(str(e)) from None
    cfg: RigConfig | None = None
    source = "log"
    if stored is not None:
        try:
            cfg, dropped = config_from_log(stored)
        except ConfigError as e:
            raise ReportError(f"{mcap}: {e}") from None
        if dropped:
            source = f"log (without {', '.join(dropped)}: defaults in their place)"
    partial = not is_finished(mcap)
    summary_path = mcap.parent / "summary.json"
    summary = None
    if summary_path.is_file() and not partial:  # a partial log's summary is another run's
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, ValueError) as e:
            raise ReportError(f"{summary_path}: not readable JSON ({e})") from None
        if not isinstance(summary, dict):
            raise ReportError(f"{summary_path}: not a run summary (it holds a JSON "
                              f"{type(summary).__name__}, not an object)")
    if cfg is None:
        if summary is None:
            raise ReportError(f"{mcap}: the log predates the config record and there is no "
                              "summary.json beside it to rebuild the config from")
        try:
            cfg = _rebuilt_config(summary)
        except (ConfigError, KeyError, ValueError) as e:
            raise ReportError(f"{summary_path}: cannot rebuild the run's config ({e})"
                              ) from None
        source = "summary.json"
    return mcap, messages, cfg, summary, source, partial


def load_run(run: str | Path) -> tuple[RunData, Path]:
    """The run at RUN (a directory with run.mcap, or an .mcap path) and its directory."""
    mcap, messages, cfg, summary, source, partial = open_run(run)
    if not messages.get("/servo/tick"):
        raise ReportError(f"{mcap}: the log has no servo ticks"
                          + (" (a partial log: its run did not finish)" if partial else ""))
    return run_data(cfg, summary, messages, source, partial), mcap.parent


def run_data(cfg: RigConfig, summary: dict | None, messages: dict, source: str = "log",
             partial: bool = False) -> RunData:
    """A run as the figures need it, from its messages by topic (read back from a log, or
    a run's own in memory: rig.api)."""
    return RunData(cfg, summary, concat(messages, "/servo/tick"),
                   concat(messages, "/plant/truth"),
                   [m for _, m in messages.get("/plant/events", [])],
                   [m for _, m in messages.get("/servo/events", [])], source, partial)


# ---- the shared style ----------------------------------------------------------------

_RC = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
       "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 120, "figure.dpi": 120,
       "lines.linewidth": 1.0, "legend.framealpha": 0.85}

COLORS = {"true": "#1f77b4", "servo": "#d62728", "set": "black", "believed": "#7f7f7f",
          "desired": "#2ca02c", "planned": "#9467bd", "transition": "#ff7f0e",
          "constrained": "#17becf"}


def styled(fn: Callable[..., Figure]) -> Callable[..., Figure]:
    """Build the figure under the report's rcParams (fonts, grid, dpi)."""
    @functools.wraps(fn)
    def wrapper(*args: object, **kwargs: object) -> Figure:
        with matplotlib.rc_context(_RC):
            return fn(*args, **kwargs)
    return wrapper


def _figure(run: RunData, what: str, nrows: int = 1, ncols: int = 1,
            size: tuple[float, float] = (9.0, 5.5), **kw: object) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=size, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False, **kw)).ravel()
    fig.suptitle(f"{what}\n{run.title}", fontsize=10)
    return fig, axes


def _legend_below(fig: Figure, axes: np.ndarray, ncols: int = 4) -> None:
    """One legend for the whole figure, under the panels, so it never covers data."""
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=ncols)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of mask."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _shade_laws(ax: object, run: RunData) -> None:
    """Shade the ticks the servo ran its transition and constrained laws."""
    for law, name in ((TRANSITION, "transition"), (CONSTRAINED, "constrained")):
        for i, (a, b) in enumerate(_runs(run.tick["law"] == law)):
            t1 = run.t[b - 1] + run.period
            ax.axvspan(run.t[a], t1, color=COLORS[name], alpha=0.12, lw=0,
                       label=f"{name} law" if i == 0 else None)


def _mark_events(ax: object, run: RunData) -> None:
    """Vertical lines at first contact (plant), switch to the transition law and stable
    contact (servo)."""
    start = ("constrained law (stable contact)" if run.cfg.servo.control == "transition"
             else "constrained law (planned point A)")
    marks = (("plant", "touch", None, "first contact (plant)", ":", "black"),
             ("servo", "law", "transition", "switch to transition law", "--",
              COLORS["transition"]),
             ("servo", "law", "constrained", start, "-.", COLORS["constrained"]))
    for source, kind, detail, label, ls, color in marks:
        t = run.event_time(source, kind, detail)
        if t is not None:
            ax.axvline(t, ls=ls, color=color, lw=1.0, label=label)


def _note(ax: object, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center",
            fontsize=9, color="0.3", wrap=True)


# ---- the figures ---------------------------------------------------------------------


@styled
def fig_normal_force(run: RunData) -> Figure:
    """The thesis's main plot: how the contact force rises, overshoots and settles."""
    t_c = run.event_time("plant", "touch")
    if t_c is None:  # nothing to zoom on: one panel
        fig, axes = _figure(run, "Normal force", 1, 1, size=(9.0, 4.5))
    else:
        fig, axes = _figure(run, "Normal force", 2, 1, size=(9.0, 7.5))
    for a in axes:
        _shade_laws(a, run)
        a.plot(run.t_truth, run.truth["f_n"], color=COLORS["true"], lw=0.8,
               label="true $f_n$ (plant)")
        a.step(run.t, run.tick["f_n"], where="post", color=COLORS["servo"], lw=0.9,
               label="$f_n$ the servo read")
        a.step(run.t, run.tick["f_nd"], where="post", color=COLORS["set"], ls="--", lw=1.0,
               label="set point $f_{nd}$")
        _mark_events(a, run)
        losses = [e["t_ns"] * 1e-9 for e in run.plant_events if e["kind"] == "loss"]
        if losses:
            a.plot(losses, np.zeros(len(losses)), "x", color="black", ms=6, mew=1.2,
                   label="contact lost (plant)")
        a.set_xlabel("time [s]")
        a.set_ylabel("normal force [N]")
    axes[0].set_xlim(run.t[0], run.t[-1] + run.period)
    if t_c is None:
        axes[0].set_title("whole run (the tip never touched a surface)")
    else:
        axes[0].set_title("whole run")
        zoom = axes[1]
        lo, hi = t_c - ZOOM_S[0], t_c + ZOOM_S[1]
        zoom.set_xlim(lo, hi)
        sel = (run.t_truth >= lo) & (run.t_truth <= hi)
        top = max(float(np.max(run.truth["f_n"][sel], initial=0.0)),
                  float(np.max(run.tick["f_nd"], initial=0.0)))
        zoom.set_ylim(-0.05 * top - 1, 1.12 * top + 1)
        zoom.set_title(f"around the first impact (t = {t_c:.3f} s)")
    _legend_below(fig, axes)
    return fig


@styled
def fig_tracking_error(run: RunData) -> Figure:
    """Where the tip is against where the servo wanted it, split along the surface's
    normal (what the force loop fights) and tangent (what the position loop tracks)."""
    n, t, names = run.frames
    dp = run.tips("tick") - run.tips("desired")
    errs = (np.einsum("ij,ij->i", dp, n), np.einsum("ij,ij->i", dp, t))
    s = run.summary or {}
    rms = (s.get("normal_error_rms_m"), s.get("tangential_error_rms_m"))
    fig, axes = _figure(run, "Tracking error (tip minus the servo's desired tip)", 2, 1,
                        size=(9.0, 7.0), sharex=True)
    titles = (("normal: along the outward normal n (positive: off the surface)",
               "tangential: along t (the direction of travel on A-B)")
              if run.surface_kind != "none" else ("along x (no workpiece)",
                                                  "along y (no workpiece)"))
    colors = (COLORS["true"], COLORS["servo"])
    for ax, e, name, r, title, c in zip(axes, errs, names, rms, titles, colors, strict=True):
        _shade_laws(ax, run)
        ax.plot(run.t, e * 1e3, color=c, label=f"{name} error (tip - desired tip)")
        _mark_events(ax, run)
        ax.set_ylabel(f"{name} error [mm]")
        if r is not None and run.surface_kind != "none":
            title += f"; RMS over the constrained law {r * 1e3:.3f} mm"
        ax.set_title(title)
    axes[1].set_xlabel("time [s]")
    axes[1].set_xlim(run.t[0], run.t[-1] + run.period)
    _legend_below(fig, axes, ncols=4)
    return fig


def _draw_surfaces(ax: object, run: RunData, xlim: tuple, ylim: tuple) -> None:
    """The true surface (solid, material hatched) and the believed one (dashed), mm."""
    cfg = run.cfg
    if run.surface_kind == "wall":
        w = cfg.plant.wall
        ta = math.tan(w.alpha_rad)
        y = np.linspace(ylim[0], ylim[1], 50)
        x_true = (w.d_believed_m - w.zeta_m) * 1e3 - y * ta
        x_bel = w.d_believed_m * 1e3 - y * ta
        ax.fill_betweenx(y, x_true, max(xlim[1], float(x_true.max())) + 1e3, color="0.88",
                         lw=0, zorder=0, label="workpiece (true)")
        ax.plot(x_true, y, color="black", lw=1.6,
                label=f"true wall (d - $\\zeta$ = {(w.d_believed_m - w.zeta_m) * 1e3:.1f}"
                " mm at y = 0)")
        ax.plot(x_bel, y, color=COLORS["believed"], ls="--", lw=1.3,
                label=f"believed wall (planner's d = {w.d_believed_m * 1e3:.1f} mm)")
    elif run.surface_kind == "cylinder":
        c = cfg.plant.cylinder
        cx, cy, R = c.center_m[0] * 1e3, c.center_m[1] * 1e3, c.radius_m * 1e3
        ph = np.linspace(0, 2 * math.pi, 721)
        ax.fill(cx + R * np.cos(ph), cy + R * np.sin(ph), color="0.88", lw=0, zorder=0,
                label="workpiece (true)")
        ax.plot(cx + R * np.cos(ph), cy + R * np.sin(ph), color="black", lw=1.6,
                label=f"true = believed cylinder (R = {R:.0f} mm)")


@styled
def fig_path(run: RunData) -> Figure:
    """The tip's Cartesian path against the true and the believed surface: shows where
    the plan expected the wall, where it was, and how the tip landed."""
    tip = run.tips("truth") * 1e3
    des = run.tips("desired") * 1e3
    try:
        planned = generate(run.cfg).p * 1e3
    except ValueError:
        planned = None
    t_c = run.event_time("plant", "touch")
    if t_c is None:  # nothing to zoom on: one panel
        fig, axes = _figure(run, "Cartesian tip path", 1, 1, size=(7.0, 7.0))
    else:
        fig, axes = _figure(run, "Cartesian tip path", 1, 2, size=(9.0, 7.5),
                            width_ratios=(1.0, 1.3))
    pad = 8.0
    boxes = [(axes[0], (tip[:, 0].min() - pad, tip[:, 0].max() + pad),
              (tip[:, 1].min() - pad, tip[:, 1].max() + pad))]
    if t_c is not None:
        i = min(int(np.searchsorted(run.t_truth, t_c)), tip.shape[0] - 1)
        xc, yc = tip[i]
        half = max(6.0, 1.6 * run.cfg.plant.wall.zeta_m * 1e3)
        boxes.append((axes[1], (xc - 2 * half, xc + half), (yc - 2 * half, yc + 2 * half)))
    for a, xlim, ylim in boxes:
        _draw_surfaces(a, run, xlim, ylim)
        if planned is not None:
            a.plot(planned[:, 0], planned[:, 1], color=COLORS["planned"], ls=":", lw=1.2,
                   label="planned path" + (" (believed surface)"
                                           if run.surface_kind != "none" else ""))
        a.plot(des[:, 0], des[:, 1], color=COLORS["desired"], ls="--", lw=1.0,
               label="desired (servo, after modification)")
        a.plot(tip[:, 0], tip[:, 1], color=COLORS["true"], lw=1.0, label="tip (plant)")
        if t_c is not None:
            a.plot(*tip[min(int(np.searchsorted(run.t_truth, t_c)), tip.shape[0] - 1)], "o",
                   color=COLORS["servo"], ms=5, label="first contact")
        a.set_xlim(*xlim)
        a.set_ylim(*ylim)
        a.set_aspect("equal", adjustable="box")
        a.set_xlabel("x [mm]")
        a.set_ylabel("y [mm]")
    axes[0].set_title("whole task" if t_c is not None else
                      "whole task (the tip never touched a surface)")
    if t_c is not None:
        axes[1].set_title("near the first impact")
    _legend_below(fig, axes, ncols=3)
    return fig


def _per_cycle_l2(run: RunData, e: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, list]:
    cycles = np.unique(run.tick["cycle"])
    vals = []
    for c in cycles:
        sel = mask & (run.tick["cycle"] == c)
        vals.append(math.sqrt(float(np.sum(e[sel] ** 2)) * run.period) if sel.any() else None)
    return cycles, vals


def _bars(ax: object, cycles: np.ndarray, vals: list, color: str, label: str, fmt: str
          ) -> None:
    x = cycles + 1
    h = [v if v is not None else 0.0 for v in vals]
    bars = ax.bar(x, h, color=color, width=0.6, label=label)
    ax.bar_label(bars, labels=[fmt.format(v) if v is not None else "-" for v in vals],
                 padding=2, fontsize=8)
    ax.set_xticks(x)
    ax.set_xlabel("cycle [-]")
    ax.set_ylim(0, max(h + [1e-9]) * 1.35)


@styled
def fig_error_l2(run: RunData) -> Figure:
    """The thesis's per-cycle L2 norms: does the error shrink as the estimates adapt?"""
    cons = run.tick["law"] == CONSTRAINED
    if cons.any():
        fig, (af, ap) = _figure(run, "Error L2 norm per cycle", 1, 2, size=(9.0, 4.2))
        e = run.fn_true_at_ticks - run.tick["f_nd"]
        cycles, vals = _per_cycle_l2(run, e, cons)
        _bars(af, cycles, vals, COLORS["true"], "true $f_n$ - $f_{nd}$, constrained law",
              "{:.2f}")
        af.set_ylabel(r"force error L2 [N s$^{1/2}$]")
        af.set_title(r"force: $\sqrt{\sum e_f^2 T_s}$ over the constrained law")
        af.legend(loc="upper center")
    else:  # no force regulation in this run: the position error alone
        fig, (ap,) = _figure(run, "Error L2 norm per cycle (no constrained law in this run)",
                             1, 1, size=(6.0, 4.2))
    cycles = np.unique(run.tick["cycle"])
    vals = [v * 1e3 for v in tracking_error_l2(run.cfg, run.tick)["tip_m"]]
    _bars(ap, cycles, vals, COLORS["desired"], "|tip - desired tip|, whole cycle", "{:.3f}")
    ap.set_ylabel(r"position error L2 [mm s$^{1/2}$]")
    ap.set_title(r"tip position: $\sqrt{\sum |e_p|^2 T_s}$ over the cycle")
    ap.legend(loc="upper center")
    return fig


@styled
def fig_estimates(run: RunData) -> Figure:
    """The adaptive laws' estimates against the plant's true values."""
    fig, axes = _figure(run, "Parameter and tangential-force estimates", 2, 2,
                        size=(9.0, 6.5), sharex=True)
    arm = run.cfg.plant.arm
    rows = [(f"beta{i}", f"p_{i}", rf"$\hat{{p}}_{i}$", getattr(arm, f"p{i}"), r"kg m$^2$")
            for i in (1, 2, 3)]
    rows.append(("xi_hat", r"\xi", r"$\hat{\xi}$", xi_true(run.cfg), "-"))
    for ax, (field, name, hat, true, unit) in zip(axes, rows, strict=True):
        _shade_laws(ax, run)
        ax.plot(run.t, run.tick[field], color=COLORS["servo"], lw=1.2,
                label="estimate (servo)")
        ax.axhline(true, color="black", ls="--", lw=1.0, label="true value (plant)")
        ax.set_ylabel(f"{hat} [{unit}]")
        what = r"$\hat\beta$ component" if field != "xi_hat" else "tangential coefficient"
        ax.set_title(f"{what} {hat}: true ${name}$ = {true:g}" + ("" if unit == "-" else
                                                                 f" {unit}"))
        lo = min(float(np.min(run.tick[field])), true)
        hi = max(float(np.max(run.tick[field])), true)
        span = max(hi - lo, 0.05 * abs(true), 0.01 if field == "xi_hat" else 1e-3)
        ax.set_ylim(lo - 0.1 * span, hi + 0.25 * span)
    for ax in axes[2:]:
        ax.set_xlabel("time [s]")
    _legend_below(fig, axes)
    return fig


def welch_psd(x: np.ndarray, rate: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (Hann, half overlap, mean removed per segment), units^2/Hz."""
    nperseg = min(nperseg, x.size)
    step = max(1, nperseg // 2)
    w = np.hanning(nperseg)
    scale = 1.0 / (rate * np.sum(w**2))
    segs = [x[i:i + nperseg] for i in range(0, x.size - nperseg + 1, step)]
    p = np.mean([np.abs(np.fft.rfft(w * (s - s.mean()))) ** 2 for s in segs], axis=0) * scale
    p[1:] *= 2.0
    if nperseg % 2 == 0:
        p[-1] /= 2.0
    return np.fft.rfftfreq(nperseg, 1.0 / rate), p


@styled
def fig_spectrum(run: RunData) -> Figure:
    """What the force loop feeds on in steady contact: the servo's once-per-tick f_n
    holds the sensor's 30-40 Hz components (folded down from higher rates) or not."""
    idx = run.steady
    window = f"constrained law after its first {SETTLE_S:g} s"
    what = "Normal force spectrum over steady contact"
    if idx.size < 64:  # no steady contact (free motion, a bouncing run): the whole run
        idx = np.arange(run.t.size)
        window = "whole run: no steady contact in it"
        what = "Normal force spectrum (no steady contact: the whole run)"
    fig, (ax,) = _figure(run, what, size=(9.0, 5.0))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(r"PSD of $f_n$ [N$^2$/Hz]")
    rate = 1.0 / run.period
    ax.axvspan(*BAND_HZ, color=COLORS["transition"], alpha=0.15,
               label=f"{BAND_HZ[0]:.0f}-{BAND_HZ[1]:.0f} Hz band")
    t0, t1 = run.t[idx[0]], run.t[idx[-1]] + run.period
    sel = (run.t_truth >= t0) & (run.t_truth < t1)
    if sel.sum() > 256:
        truth_rate = 1.0 / float(np.median(np.diff(run.t_truth[sel])))
        ft, pt = welch_psd(run.truth["f_n"][sel].astype(float), truth_rate,
                           int(256 * truth_rate / rate))
        keep = (ft <= rate / 2) & (ft > 0)
        if np.any(pt[keep] > 0):
            ax.semilogy(ft[keep], pt[keep], color=COLORS["true"], lw=0.9,
                        label="true $f_n$ (plant, every step)")
    f, p = welch_psd(run.tick["f_n"][idx], rate, 256)
    noise = (run.summary or {}).get("noise_30_40Hz_N")
    extra = f", 30-40 Hz RMS {noise:.3f} N" if noise is not None else ""
    ax.semilogy(f[1:], p[1:], color=COLORS["servo"], lw=1.3,
                label=f"$f_n$ the servo read (once per tick, {rate:.0f} Hz){extra}")
    ax.set_xlim(0, rate / 2)
    ax.set_title(f"Welch PSD (Hann, 256 ticks, half overlap), t = {t0:.2f}-{t1:.2f} s, "
                 f"{window}", fontsize=9)
    _legend_below(fig, np.array([ax]), ncols=3)
    return fig


# name, builder, caption (index.html)
FIGURES: tuple[tuple[str, Callable[[RunData], Figure], str], ...] = (
    ("normal_force.png", fig_normal_force,
     "Normal force: the plant's true f_n, the f_n the servo read each tick and the set point "
     "f_nd, with the servo's laws shaded and first contact, the switch to the transition law "
     "and stable contact marked; below, the first impact."),
    ("tracking_error.png", fig_tracking_error,
     "Tracking error: the tip (resolvers, forward kinematics) minus the servo's desired tip "
     "(its q_d after trajectory modification), along the surface normal n and tangent t."),
    ("path.png", fig_path,
     "Cartesian tip path (mm, equal aspect) with the true surface, the believed one, the "
     "planned path and the servo's modified desired path; right, the first impact."),
    ("error_l2.png", fig_error_l2,
     "L2 norm per cycle of the force error (true f_n - f_nd over the constrained law) and "
     "of the tip position error over the whole cycle."),
    ("estimates.png", fig_estimates,
     "Estimates: beta_hat = (p1, p2, p3) and xi_hat against the plant's true values "
     "(dashed)."),
    ("spectrum.png", fig_spectrum,
     "Spectrum of the normal force over steady contact: the servo's once-per-tick f_n and "
     "the plant's true f_n, the 30-40 Hz band shaded."),
)


# ---- index.html ----------------------------------------------------------------------

def _fmt(v: object, scale: float = 1.0, fmt: str = "{:.3f}", unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return ", ".join(_fmt(x, scale, fmt) for x in v) + (f" {unit}" if unit else "")
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return fmt.format(v * scale) + (f" {unit}" if unit else "")
    return str(v)


_TABLE = (
    ("experiment", "experiment", 1, "{}", ""), ("mode", "mode", 1, "{}", ""),
    ("law", "law (import path)", 1, "{}", ""), ("control", "control", 1, "{}", ""),
    ("clock", "clock", 1, "{}", ""),
    ("zeta_m", "zeta (wall location uncertainty)", 1e3, "{:.2f}", "mm"),
    ("seed", "seed", 1, "{}", ""), ("sim_time_s", "simulated time", 1, "{:.2f}", "s"),
    ("first_contact_s", "first contact", 1, "{:.4f}", "s"),
    ("switch_s", "switch to transition law", 1, "{:.4f}", "s"),
    ("switching_delay_s", "switching delay", 1e3, "{:.2f}", "ms"),
    ("filter_delay_s", "filter delay", 1e3, "{:.2f}", "ms"),
    ("peak_normal_force_N", "peak normal force", 1, "{:.1f}", "N"),
    ("rebounds", "rebounds", 1, "{}", ""),
    ("observed_peak_normal_force_N", "peak normal force as read", 1, "{:.1f}", "N"),
    ("observed_rebounds", "rebounds as read", 1, "{}", ""),
    ("force_rise_time_s", "force rise time (10-90 %)", 1e3, "{:.1f}", "ms"),
    ("force_overshoot_pct", "force overshoot", 1, "{:.1f}", "%"),
    ("force_error_l2", "force error L2 (constrained law)", 1, "{:.3f}", "N s^1/2"),
    ("force_error_rms_N", "force error RMS", 1, "{:.3f}", "N"),
    ("normal_error_rms_m", "normal error RMS", 1e3, "{:.4f}", "mm"),
    ("tangential_error_rms_m", "tangential error RMS", 1e3, "{:.4f}", "mm"),
    ("noise_30_40Hz_N", "30-40 Hz noise RMS", 1, "{:.4f}", "N"),
    ("xi_true", "xi true", 1, "{:.3f}", ""), ("xi_hat_final", "xi_hat final", 1, "{:.3f}", ""),
    ("beta_hat_final", "beta_hat final (p1, p2, p3)", 1, "{:.4f}", "kg m^2"),
    ("realtime_factor", "realtime factor", 1, "{:.1f}", "x"),
)


def index_html(run: RunData, pngs: list[str]) -> str:
    """The report page: the summary table and every figure with its caption."""
    title = html.escape(run.title.replace(r"$\zeta$", "zeta"))
    rows = []
    if run.summary is not None:
        s = run.summary
        for key, label, scale, fmt, unit in _TABLE:
            if key in s:
                rows.append(f"<tr><th>{html.escape(label)}</th>"
                            f"<td>{html.escape(_fmt(s[key], scale, fmt, unit))}</td></tr>")
        d = s.get("sample_delay_s")
        if d:
            rows.append("<tr><th>sample delay (min / p50 / max)</th><td>"
                        f"{d['min'] * 1e3:.2f} / {d['p50'] * 1e3:.2f} / {d['max'] * 1e3:.2f} ms"
                        "</td></tr>")
        faults = ", ".join(str(f.get("code")) for f in s.get("faults", [])) or "none"
        rows.append(f"<tr><th>faults</th><td>{html.escape(faults)}</td></tr>")
        table = "<table>\n" + "\n".join(rows) + "\n</table>"
    else:
        table = "<p>No summary.json beside the log.</p>"
    if run.config_source == "summary.json":
        note = ("<p class=note>This log predates the config record: the surfaces and the "
                "arm were rebuilt from summary.json's experiment, mode, control, zeta and "
                "seed; flags such as --speed, --force or --set of the original run are not "
                "known.</p>")
    elif run.config_source != "log":
        note = ("<p class=note>This log was written by an older rig: its config was read "
                f"from the {html.escape(run.config_source)}.</p>")
    else:
        note = ""
    if run.partial:
        note += (f"<p class=note>{html.escape(PARTIAL_NOTE)}: the figures end at its last "
                 "whole chunk.</p>")
    captions = {name: cap for name, _, cap in FIGURES}
    figs = "\n".join(
        f'<figure><a href="{html.escape(p)}"><img src="{html.escape(p)}" '
        f'alt="{html.escape(p)}"></a><figcaption>{html.escape(captions.get(p, p))}'
        "</figcaption></figure>" for p in pngs)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>rig report: {title}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; max-width: 1100px; }}
table {{ border-collapse: collapse; margin-bottom: 1.5em; }}
th, td {{ border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; font-size: 0.9em; }}
th {{ background: #f4f4f4; font-weight: normal; }}
figure {{ margin: 0 0 2em 0; }}
img {{ max-width: 100%; border: 1px solid #ddd; }}
figcaption {{ font-size: 0.9em; color: #333; }}
.note {{ color: #a33; }}
</style>
</head>
<body>
<h1>rig report</h1>
<p>{title}</p>
{note}
<h2>Summary</h2>
{table}
<h2>Figures</h2>
{figs}
</body>
</html>
"""


def write_report(run: str | Path | RunData, out: str | Path | None = None,
                 on_written: Callable[[Path], None] | None = None,
                 on_partial: Callable[[str], None] | None = None) -> list[Path]:
    """Every figure as a PNG and index.html into out (default RUN/report; a RunData, a
    run held in memory, needs out); returns the paths written, in order, each also passed
    to on_written as soon as it exists. on_partial(why) hears of a partial log."""
    if isinstance(run, RunData):
        if out is None:
            raise ReportError("a run kept in memory has no folder: give the report's out")
        data, out_dir = run, Path(out)
    else:
        data, run_dir = load_run(run)
        out_dir = Path(out) if out is not None else run_dir / "report"
    if data.partial and on_partial is not None:
        on_partial(PARTIAL_NOTE)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ReportError(f"{out_dir}: cannot create the report folder ({e})") from None
    written: list[Path] = []
    for name, build, _ in FIGURES:
        fig = build(data)
        path = out_dir / name
        fig.savefig(path)
        written.append(path)
        if on_written is not None:
            on_written(path)
    index = out_dir / "index.html"
    index.write_text(index_html(data, [p.name for p in written]))
    written.append(index)
    if on_written is not None:
        on_written(index)
    return written

