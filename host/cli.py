"""The `rig` command line. A user mistake is one line on stderr and exit status 2; a
traceback means a bug in the rig."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from shared.config import ConfigError, load_config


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
    return parser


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


_COMMANDS = {"impact": _cmd_impact}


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


if __name__ == "__main__":
    sys.exit(main())
