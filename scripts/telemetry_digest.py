"""Digest of a run's telemetry for the default config and every mode x control (inline
clock): one SHA-256 per topic over every message's log time, field dtypes and shapes and
its values as JSON (as the log stored them before its batched channels became protobuf). Usage:
python -m scripts.telemetry_digest --save FILE (record a baseline) or --check FILE
(compare against one; exit status 1 on any difference)."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

from rig.cli import build_parser, run_config
from rig.inline import run_inline
from rig.recorder import encode_json
from shared.config import CONFIG_DIR, RigConfig, load_config


def configs() -> dict[str, RigConfig]:
    """The default rig and modes 1-5 x transition/direct, one cycle each."""
    out = {"default": run_config(build_parser().parse_args(["run"]))}
    for mode in range(1, 6):
        for control in ("transition", "direct"):
            out[f"mode{mode}-{control}"] = load_config(
                [CONFIG_DIR / "modes" / f"mode{mode}.toml"],
                ["task.cycles=1", f'servo.control="{control}"'])
    return out


def digest(messages: dict) -> dict[str, str]:
    """SHA-256 per topic of (time, field types, encoded payload) of every message."""
    out = {}
    for topic in sorted(messages):
        h = hashlib.sha256()
        for t_ns, msg in messages[topic]:
            h.update(str(int(t_ns)).encode())
            for name, v in msg.items():
                kind = f"{v.dtype.str}{v.shape}" if isinstance(v, np.ndarray) else type(v).__name__
                h.update(f"{name}:{kind};".encode())
            h.update(encode_json(msg))  # the values, whatever the log's encoding
        out[topic] = f"{h.hexdigest()} ({len(messages[topic])} msgs)"
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--save")
    g.add_argument("--check")
    args = ap.parse_args()
    result = {}
    for name, cfg in configs().items():
        messages, facts = run_inline(cfg, None)
        result[name] = digest(messages)
        print(f"{name:<22} {facts['wall_time_s']:.2f} s", flush=True)
    if args.save:
        with open(args.save, "w") as f:
            json.dump(result, f, indent=1)
        return 0
    with open(args.check) as f:
        base = json.load(f)
    bad = [(n, t) for n in sorted(set(base) | set(result))
           for t in sorted(set(base.get(n, {})) | set(result.get(n, {})))
           if base.get(n, {}).get(t) != result.get(n, {}).get(t)]
    for n, t in bad:
        print(f"DIFFER {n} {t}")
    print("identical" if not bad else f"{len(bad)} topic(s) differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
