"""Run every integration mode with both controls under the virtual clock (four processes)
and the inline clock, and compare the telemetry channel by channel (payloads and log
times). Usage: python scripts/check_determinism.py [--cycles N]. Exit status 1 on any
difference."""

from __future__ import annotations

import argparse
import sys

from rig.inline import run_inline
from rig.launcher import run_processes
from rig.recorder import channels_equal
from shared.config import CONFIG_DIR, load_config


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=1)
    args = ap.parse_args()
    failed = 0
    for mode in range(1, 6):
        for control in ("transition", "direct"):
            cfg = load_config([CONFIG_DIR / "modes" / f"mode{mode}.toml"],
                              [f"task.cycles={args.cycles}", f'servo.control="{control}"'])
            virtual, fv = run_processes(cfg, None)
            inline, fi = run_inline(cfg, None)
            bad = channels_equal(virtual, inline)
            failed += bool(bad)
            print(f"mode {mode} {control:<10} virtual {fv['wall_time_s']:.2f} s, inline "
                  f"{fi['wall_time_s']:.2f} s: {'identical' if not bad else 'DIFFER ' + str(bad)}",
                  flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
