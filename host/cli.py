"""The `rig` command line. A user mistake is one line on stderr and exit status 2; a
traceback means a bug in the rig."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from shared.config import CONFIG_DIR, ConfigError, load_config


class UsageError(Exception):
    """A bad flag or value, already worded for the user."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        raise UsageError(f"{self.prog}: {message}")


def _bounded_float(name: str, lo: float, hi: float, lo_open: bool = True):  # noqa: ANN202
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
            rel = ">" if lo_open else ">="
            raise argparse.ArgumentTypeError(f"{name} must be {rel} {lo} and <= {hi}, got {text}")
        return v

    return parse


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file laid over the defaults (repeatable, later wins)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override one config key, e.g. --set plant.contact.stiffness=5e6")


def _add_report_parser(sub: argparse._SubParsersAction) -> None:
    rep = sub.add_parser(
        "report", help="PNG figures and index.html from a run's log",
        description="Plot a run's MCAP as the thesis's figure kinds (normal force, tracking "
        "error, Cartesian path with the true and believed wall, force error L2 per cycle, "
        "beta_hat and xi_hat, force spectrum) and write them with an index.html.")
    rep.add_argument("run", nargs="?", default="runs/latest", metavar="RUN",
                     help="a run directory holding run.mcap (and summary.json), or an .mcap "
                     "file (default runs/latest)")
    rep.add_argument("--out", metavar="DIR", help="output folder (default RUN/report)")


def build_parser() -> argparse.ArgumentParser:
    """The whole command tree (also used by the tests to check every --help)."""
    parser = _Parser(prog="rig", description="A software rig of a three-processor "
                     "force-controlled robot (host CPU, servo DSP, force-sensor DSP).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    imp = sub.add_parser(
        "impact", help="free-impact study (thesis 5.3.1)",
        description="Send the tip at the true wall with torques cut just before contact and "
        "report velocities before and after, impulses, the kinetic-energy drop and bounces, "
        "beside the ideal-impact prediction of the tangential jump from H = J M^-1 J^T. "
        "Velocities are along n (outward normal: approach is negative) and t (+y along the "
        "wall).")
    imp.add_argument("--speed", type=_bounded_float("--speed", 0.0, 2.0), default=0.2,
                     help="approach speed, m/s (0 < v <= 2; default 0.2)")
    imp.add_argument("--angle", type=_bounded_float("--angle", 0.0, 90.0), default=45.0,
                     help="angle between approach and wall, deg (90 = head-on; default 45)")
    imp.add_argument("--elbow", choices=("up", "down"), default="up",
                     help="arm posture: up (q2 < 0) or down (q2 > 0)")
    imp.add_argument("--sweep", action="store_true",
                     help="run the thesis's grid (impact.speeds_mps x angles_deg x elbows)")
    imp.add_argument("--json", action="store_true", help="print JSON instead of a table")
    _add_config_flags(imp)
    _add_report_parser(sub)

    run = sub.add_parser(
        "run", help="one full rig run (the complete task by default)",
        description="Run the rig once: write OUT/run.mcap and OUT/summary.json and print a "
        "short table. With no flags: the straight wall, zeta = 5 mm, low speed, 45 N, mode 5, "
        "transition control, one cycle. Layering: defaults < --experiment < --mode < "
        "--config < the experiment flags < --set.")
    run.add_argument("--experiment", metavar="NAME",
                     help="a named experiment from config/experiments: "
                     + ", ".join(experiments()))
    run.add_argument("--mode", type=int, metavar="1-5", help="integration mode (config/modes)")
    run.add_argument("--control", choices=("transition", "direct"),
                     help="transition control or the direct-switch baseline")
    run.add_argument("--clock", choices=("inline", "virtual", "wall"), default="virtual",
                     help="virtual (default): four OS processes over shared-memory DPRAM in "
                     "deterministic lock-step; inline: the same stages in one process (the "
                     "determinism oracle); wall: the four processes in real time on absolute "
                     "deadlines, reporting lateness and missed deadlines per process")
    run.add_argument("--zeta", type=_bounded_float("--zeta", 0.0, 0.05, lo_open=False),
                     metavar="METRES", help="wall location uncertainty (the true wall is this "
                     "much closer), 0..0.05 m")
    run.add_argument("--speed", choices=("low", "high"), help="task speed (0.068 / 0.14 m/s)")
    run.add_argument("--force", type=_bounded_float("--force", 0.0, 150.0, lo_open=False),
                     metavar="NEWTONS", help="desired normal force, 0..150 N")
    run.add_argument("--force-rate", type=_bounded_float("--force-rate", 1.0, 20000.0),
                     metavar="HZ", help="force DSP sampling rate (modes 2-5)")
    run.add_argument("--cycles", type=_positive_int("--cycles"), metavar="N",
                     help="task cycles")
    run.add_argument("--seed", type=_positive_int("--seed", allow_zero=True), metavar="N",
                     help="noise and burr seed")
    run.add_argument("--out", default="runs/latest", metavar="DIR",
                     help="output folder (default runs/latest)")
    run.add_argument("--json", action="store_true", help="print summary.json on stdout")
    _add_config_flags(run)
    return parser


def experiments() -> list[str]:
    """Names of the experiments in config/experiments."""
    return sorted(p.stem for p in (CONFIG_DIR / "experiments").glob("*.toml"))


def _positive_int(name: str, allow_zero: bool = False):  # noqa: ANN202
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number, got {text!r}"
                                             ) from None
        if v < 0 or (v == 0 and not allow_zero):
            raise argparse.ArgumentTypeError(f"{name} must be {'>= 0' if allow_zero else '> 0'}"
                                             f", got {text}")
        return v

    return parse


def run_config(args: argparse.Namespace) -> dict:
    """The layered config of a `rig run` (also used by the benches)."""
    files: list[Path] = []
    if args.experiment is not None:
        path = CONFIG_DIR / "experiments" / f"{args.experiment}.toml"
        if not path.exists():
            raise UsageError(f"rig run: unknown experiment {args.experiment!r}; valid: "
                             f"{', '.join(experiments())}")
        files.append(path)
    if args.mode is not None:
        if not 1 <= args.mode <= 5:
            raise UsageError(f"rig run: unknown mode {args.mode}; valid: 1, 2, 3, 4, 5")
        files.append(CONFIG_DIR / "modes" / f"mode{args.mode}.toml")
    files.extend(Path(f) for f in args.config)
    sets = []
    flag_keys = (("control", "servo.control", True), ("zeta", "plant.wall.zeta_m", False),
                 ("speed", "task.speed", True), ("force", "task.force_N", False),
                 ("force_rate", "force_dsp.rate_hz", False), ("cycles", "task.cycles", False),
                 ("seed", "run.seed", False), ("clock", "run.clock", True))
    for attr, key, quoted in flag_keys:
        v = getattr(args, attr)
        if v is not None:
            sets.append(f'{key}="{v}"' if quoted else f"{key}={v!r}")
    return load_config(files, sets + list(args.overrides))


_COLUMNS = (
    ("speed_mps", "v m/s", "{:.2f}"), ("angle_deg", "angle", "{:.0f}"), ("elbow", "elbow", "{}"),
    ("v_n_before", "v_n-", "{:+.4f}"), ("v_n_after", "v_n+", "{:+.4f}"),
    ("v_t_before", "v_t-", "{:+.4f}"), ("v_t_after", "v_t+", "{:+.4f}"),
    ("v_t_after_ideal", "v_t+ ideal", "{:+.4f}"), ("impulse_n", "I_n N s", "{:.4f}"),
    ("impulse_ratio", "|I_t|/I_n", "{:.3f}"), ("energy_drop_ratio", "dK/K-", "{:+.3f}"),
    ("bounces", "bounces", "{}"), ("peak_force_N", "peak N", "{:.0f}"),
)


def format_table(rows: Sequence[dict]) -> str:
    """Rows of impact results as an aligned text table."""
    cells = [[h for _, h, _ in _COLUMNS]]
    cells += [[f.format(r[k]) for k, _, f in _COLUMNS] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(_COLUMNS))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _cmd_impact(args: argparse.Namespace) -> int:
    from plant.impact import ImpactError, run_impact, sweep

    cfg = load_config(args.config, args.overrides)
    if args.sweep:
        from tqdm import tqdm

        study = cfg["impact"]
        total = len(study["speeds_mps"]) * len(study["angles_deg"]) * len(study["elbows"])
        with tqdm(total=total, desc="impacts", unit="impact", file=sys.stderr,
                  disable=None, leave=False) as bar:
            try:
                rows = sweep(cfg, on_result=lambda _r: bar.update())
            except ImpactError as e:
                raise UsageError(f"rig impact: {e}") from None
        print(json.dumps(rows, indent=2) if args.json else format_table(rows))
        return 0
    try:
        row = run_impact(cfg, args.speed, args.angle, args.elbow)
    except ImpactError as e:
        raise UsageError(f"rig impact: {e}") from None
    print(json.dumps(row, indent=2) if args.json else format_table([row]))
    return 0


_RUN_ROWS = (
    ("first_contact_s", "first contact", "{:.4f} s"), ("switch_s", "switch", "{:.4f} s"),
    ("switching_delay_s", "switching delay", "{:.4f} s"),
    ("peak_normal_force_N", "peak normal force", "{:.1f} N"), ("rebounds", "rebounds", "{}"),
    ("force_rise_time_s", "force rise time", "{:.3f} s"),
    ("force_overshoot_pct", "force overshoot", "{:.1f} %"),
    ("force_error_rms_N", "force error RMS", "{:.2f} N"),
    ("noise_30_40Hz_N", "30-40 Hz noise", "{:.3f} N"),
    ("realtime_factor", "realtime factor", "{:.1f}x"),
)


def _cmd_run(args: argparse.Namespace) -> int:
    from host.inline import run_inline
    from host.launcher import RigFaultError, run_processes
    from host.summary import summarize
    from host.trajectory import TrajectoryError

    cfg = run_config(args)
    clock = cfg["run"]["clock"]
    runner = run_inline if clock == "inline" else run_processes
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    with tqdm(total=None, desc="rig", unit="tick", file=sys.stderr, disable=None,
              leave=False) as bar:
        def progress(k: int, n: int) -> None:
            if bar.total is None:
                bar.total = n
            if k % 25 == 0 or k == n:
                bar.update(k - bar.n)

        try:
            messages, facts = runner(cfg, out, progress)
        except TrajectoryError as e:
            raise UsageError(f"rig run: {e}") from None
        except RigFaultError as e:
            print(f"error: rig run: {e}", file=sys.stderr)
            return 1
    summary = summarize(cfg, messages, facts)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    d = summary["sample_delay_s"]
    print(f"{summary['experiment']}: mode {summary['mode']}, {summary['control']} control, "
          f"zeta {summary['zeta_m'] * 1e3:.1f} mm, {summary['clock']} clock, "
          f"{summary['sim_time_s']:.1f} s simulated in {summary['wall_time_s']:.2f} s "
          f"(after {summary['startup_s']:.2f} s of start-up)")
    for key, label, fmt in _RUN_ROWS:
        v = summary[key]
        print(f"  {label:<18} {'-' if v is None else fmt.format(v)}")
    if d:
        print(f"  {'sample delay':<18} {d['min'] * 1e3:.2f} / {d['p50'] * 1e3:.2f} / "
              f"{d['max'] * 1e3:.2f} ms (min / p50 / max)")
    print(f"  log: {out / 'run.mcap'}, summary: {out / 'summary.json'}")
    return 0


_COMMANDS = {"impact": _cmd_impact, "run": _cmd_run}


def _cmd_report(args: argparse.Namespace) -> int:
    from host.report import ReportError, write_report

    try:
        write_report(args.run, args.out, on_written=lambda p: print(p, flush=True))
    except ReportError as e:
        raise UsageError(f"rig report: {e}") from None
    return 0


_COMMANDS["report"] = _cmd_report


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rig` console script."""
    try:
        args = build_parser().parse_args(argv)
        return _COMMANDS[args.command](args)
    except (UsageError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our stdout went away (| head)
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
