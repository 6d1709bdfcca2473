"""Where a lock-step (virtual clock) tick goes: run the four-process rig with its hand-off
trace on (RIG_TRACE, shared/process.py HandOffTrace) and line the processors up along
the tick's chain, servo(k) -> plant(k) -> force DSP(k) -> host(k) -> servo(k+1).

    python3 -m scripts.tick_trace [rig run options...]      (default: the default run)

Per processor: its work (its last wait returned -> its watermark went out) and the CPU
its waits took; per hand-off: the producer's watermark store -> the consumer's wait
returning. Means next to medians: the wall time of a run is the sum of the means, and
the gap between the two is the slow tail (a consumer that was not on a core when its
input came). The first and last 100 ticks are left out (start-up, end)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHAIN = ("servo_dsp", "plant", "force_dsp", "host")
# a processor's watermark value -> the tick it finishes (plant: resolver k+1 out at k+2;
# the plant's 1 and the host's 0 go out before the first tick)
_OFFSET = {"servo_dsp": 1, "plant": 2, "force_dsp": 1, "host": 1}
_EDGE = 100


def load(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """{processor: {field: column by tick}} from a RIG_TRACE folder."""
    from shared.process import HandOffTrace

    out = {}
    for p in CHAIN:
        rows = np.load(folder / f"{p}.npy")
        rows = rows[rows[:, 0] >= _OFFSET[p]]
        out[p] = {f: rows[:, i] for i, f in enumerate(HandOffTrace.FIELDS)}
    return out


def _stats(us: np.ndarray) -> str:
    return (f"{np.median(us):7.1f} {np.percentile(us, 99):8.1f} {us.mean():7.1f}")


def report(tr: dict[str, dict[str, np.ndarray]]) -> str:
    n = min(v["value"].size for v in tr.values())
    k = np.arange(_EDGE, n - _EDGE - 1)
    if k.size == 0:
        return "too few ticks to trace (run at least 300)"
    lines = ["                               p50      p99     mean   (us)"]
    total = 0.0
    for i, p in enumerate(CHAIN):
        t = tr[p]
        work = (t["publish_ns"][k] - t["ready_ns"][k]) / 1e3
        lines.append(f"{p + ' work':28s} {_stats(work)}   waits' CPU p50 "
                     f"{np.median(t['wait_cpu_ns'][k]) / 1e3:.1f}")
        nxt = CHAIN[(i + 1) % len(CHAIN)]
        kk = k + 1 if nxt == "servo_dsp" else k
        hand = (tr[nxt]["ready_ns"][kk] - t["publish_ns"][k]) / 1e3
        slow = hand > 100.0
        slept = np.mean(tr[nxt]["sleeps"][kk][slow] > 0) * 100 if slow.any() else 0.0
        out = np.mean(tr[nxt]["timeouts"][kk][slow] > 0) * 100 if slow.any() else 0.0
        lines.append(f"{'  -> ' + nxt:28s} {_stats(hand)}   over 100 us: {int(slow.sum())}: "
                     f"the consumer slept in {slept:.0f} %, timed out in {out:.0f} %")
        total += work.mean() + hand.mean()
    s = tr["servo_dsp"]
    tick = np.diff(s["ready_ns"][k]) / 1e3
    lines.append(f"{'servo tick to tick':28s} {_stats(tick)}   (sum of the means above "
                 f"{total:.1f})")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "RIG_TRACE": str(Path(tmp) / "trace")}
        args = argv or []
        if "--out" not in args:
            args = [*args, "--out", str(Path(tmp) / "run")]
        cmd = [sys.executable, "-c", "from rig.cli import main; main()", "run", *args]
        done = subprocess.run(cmd, env=env, timeout=600, stdout=subprocess.DEVNULL)
        if done.returncode != 0:
            print(f"tick_trace: rig run exited {done.returncode}", file=sys.stderr)
            return done.returncode
        print(report(load(Path(tmp) / "trace")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
