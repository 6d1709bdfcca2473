"""The rig from Python, for notebooks and scripts: `rig.run()` makes a run and returns a
Run (its summary, config, channels and each channel as a pandas DataFrame), `rig.load()`
opens a finished run the same way, and the benches and sweeps return their tables as
DataFrames. The `rig` command is a thin layer over these functions: a call refuses what
the command refuses, with the same one-line message, as UsageError (the command's exit
status 2), and a run that faults raises RigFaultError (exit status 1); after a safe stop
its `run` is what the run showed up to the stop (a Run kept in memory; None for a run
with an output folder, whose log holds it, and after any other fault).

pandas is the `analysis` extra: only the functions that return a DataFrame need it."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.faults import RigFaultError
from shared.config import CONFIG_DIR, ConfigError, RigConfig, layer
from shared.config import run_config as layered_run_config

if TYPE_CHECKING:
    import pandas as pd

    from rig.recorder import ChannelSchema

__all__ = ["Run", "RigFaultError", "UsageError", "bench_modes", "bench_transition", "load",
           "run", "sweep"]

ANALYSIS_EXTRA = "python3 -m pip install -e '.[analysis]'"
CLOCKS = ("inline", "virtual", "wall")
CONTROLS = ("transition", "direct")
# The `rig run` flags that set one config key: (name, key, a string value).
FLAG_KEYS = (("control", "servo.control", True), ("zeta", "plant.wall.zeta_m", False),
             ("speed", "task.speed", True), ("force", "task.force_N", False),
             ("force_rate", "force_dsp.rate_hz", False), ("cycles", "task.cycles", False),
             ("seed", "run.seed", False), ("clock", "run.clock", True))


class UsageError(Exception):
    """A bad argument, config, file or environment, worded as the one line the `rig`
    command prints for it (and exits 2)."""


Progress = Callable[[int, int], None]


def experiments() -> list[str]:
    """Names of the experiments in config/experiments."""
    return sorted(p.stem for p in (CONFIG_DIR / "experiments").glob("*.toml"))


def mode_numbers() -> list[int]:
    """Numbers of the integration modes in config/modes."""
    return sorted(int(p.stem[4:]) for p in (CONFIG_DIR / "modes").glob("mode*.toml")
                  if p.stem[4:].isdigit())


def _toml(v: Any) -> str:
    """A Python value as the TOML text of a --set value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else
                                                 ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise UsageError(f"rig run: set: cannot give a {type(v).__name__} as a config value")


def _overrides(set: Mapping[str, Any] | Iterable[str] | None) -> list[str]:  # noqa: A002
    """set={key: value} (or "key=value" strings, as --set takes them) as --set items."""
    if set is None:
        return []
    if isinstance(set, Mapping):
        return [f"{k}={_toml(v)}" for k, v in set.items()]
    if isinstance(set, str):
        return [set]
    return list(set)


def run_config(experiment: str | None = None, mode: int | None = None,
               config: Sequence[str | Path] = (), set: Any = None,  # noqa: A002
               inject: Sequence[str] = (), **flags: Any) -> RigConfig:
    """The layered config of a run (shared.config.run_config): defaults < experiment <
    mode < config files < the flags (control, zeta, speed, force, force_rate, cycles,
    seed, clock) < set."""
    from shared.inject import InjectError, parse_injection

    # by name only: "../rig" must not reach a file outside config/experiments
    if experiment is not None and experiment not in experiments():
        raise UsageError(f"rig run: unknown experiment {experiment!r}; valid: "
                         f"{', '.join(experiments())}")
    if mode is not None and mode not in mode_numbers():
        raise UsageError(f"rig run: unknown mode {mode}; valid: "
                         + ", ".join(map(str, mode_numbers())))
    given = []
    for attr, key, quoted in FLAG_KEYS:
        v = flags.pop(attr, None)
        if v is not None:
            flag = f"--{attr.replace('_', '-')} {v}"
            given.append((flag, f'{key}="{v}"' if quoted else f"{key}={v!r}"))
    if flags:
        raise TypeError(f"run_config() got unexpected arguments: {', '.join(flags)}")
    cfg = layered_run_config(experiment, mode, [Path(f) for f in config], given,
                             _overrides(set))
    for text in inject:
        try:
            parse_injection(text)
        except InjectError as e:
            raise UsageError(f"rig run: {e}") from None
    if inject:
        cfg = layer(cfg, values={"inject.events": [*cfg.inject.events, *inject]},
                    where="--inject: ")
    return cfg


def checked_plan(cfg: RigConfig, who: str) -> float:
    """Refuse a config whose schedule or trajectory cannot run, before any output folder
    or process exists; returns the run's length in simulated seconds."""
    from host.trajectory import TrajectoryError, generate
    from rig.inline import check_timing, run_ticks

    try:
        check_timing(cfg)
        traj = generate(cfg)
    except (ConfigError, TrajectoryError) as e:
        raise UsageError(f"{who}: {e}") from None
    return run_ticks(cfg, len(traj)) * traj.period


def make_out(out: Path, who: str) -> None:
    """The output folder, or one line saying why it cannot be made (never a traceback)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{who}: --out {out}: cannot create the folder: "
                         f"{e.strerror or e}") from None


def _check_injections(cfg: RigConfig, end_s: float, from_flag: Sequence[str]) -> None:
    from shared.inject import parse_injection

    for text in cfg.inject.events:
        inj = parse_injection(text)
        source = "--inject" if text in from_flag else "inject.events:"
        if inj.at_s > end_s:
            raise UsageError(f"rig run: {source} {text!r}: T = {inj.at_s:g} s is after the "
                             f"run ends ({end_s:g} s simulated), so it would never happen")
        why = inj.refused_under(cfg.run.clock)
        if why:
            raise UsageError(f"rig run: {source} {text!r}: {why}")


def _runner(cfg: RigConfig) -> Callable[..., tuple[dict, dict]]:
    if cfg.run.clock == "inline":
        from rig.inline import run_inline

        return run_inline
    from rig.launcher import run_processes

    return run_processes


def run(experiment: str | None = None, mode: int | None = None,
        control: str | None = None, clock: str = "virtual", zeta: float | None = None,
        set: Mapping[str, Any] | Iterable[str] | None = None,  # noqa: A002 - as --set
        out: str | Path | None = None, *, speed: str | None = None,
        force: float | None = None, force_rate: float | None = None,
        cycles: int | None = None, seed: int | None = None,
        config: Sequence[str | Path] = (), inject: Sequence[str] = (),
        progress: Progress | None = None, live: Any = None) -> Run:
    """One rig run, as `rig run` makes it (the same defaults and layering; `set` is
    --set: {"plant.contact.stiffness": 5e6} or ["plant.contact.stiffness=5e6"]).

    out: a folder to write run.mcap and summary.json into; None keeps the run in memory
    only. progress(k, n) is called as the servo's ticks go by. live: serve the run's
    channels to Foxglove while it runs (rig/live.py): a port (True: 8765, 0: a free one),
    served for this run and printed on stderr, or a rig.live.LiveView of your own, which
    stays open for the next run."""
    if control is not None and control not in CONTROLS:
        raise UsageError(f"rig run: unknown control {control!r}; valid: "
                         + ", ".join(CONTROLS))
    if clock not in CLOCKS:
        raise UsageError(f"rig run: unknown clock {clock!r}; valid: " + ", ".join(CLOCKS))
    try:
        cfg = run_config(experiment, mode, config, set, inject, control=control, zeta=zeta,
                         speed=speed, force=force, force_rate=force_rate, cycles=cycles,
                         seed=seed, clock=clock)
        end_s = checked_plan(cfg, "rig run")
        _check_injections(cfg, end_s, inject)
    except ConfigError as e:
        raise UsageError(str(e)) from None
    out_dir = Path(out) if out is not None else None
    held = None
    if out_dir is not None:
        from rig.outdir import OutDir

        held = OutDir.claim(out_dir, "rig run", end_s)  # locked, checked and cleared
    try:
        from rig.warmup import warm_if_cold

        warm_if_cold()  # a first run: its kernels compiled in two processes at once
        if live is None or live is False:
            return _execute(cfg, out_dir, progress)
        from rig.live import DEFAULT_PORT, LiveView

        if isinstance(live, LiveView):
            return _execute(cfg, out_dir, progress, live)
        with LiveView(DEFAULT_PORT if live is True else live) as view:
            import sys

            print(f"live view: {view.url} (Foxglove: Open connection, Foxglove WebSocket)",
                  file=sys.stderr, flush=True)
            return _execute(cfg, out_dir, progress, view)
    finally:
        if held is not None:
            held.release()


def _execute(cfg: RigConfig, out_dir: Path | None, progress: Progress | None,
             live: Any = None) -> Run:
    from host.trajectory import TrajectoryError
    from rig.summary import Summarizer, summarize

    # with a log the summary is accumulated as the messages come and none is kept (the
    # run's memory then does not grow with its simulated time; Run.messages reads them
    # back from the log); a run kept in memory only holds them
    summarizer = Summarizer(cfg) if out_dir is not None else None
    try:
        messages, facts = _runner(cfg)(cfg, out_dir, progress, live=live,
                                       summarizer=summarizer)
    except TrajectoryError as e:
        raise UsageError(f"rig run: {e}") from None
    except ConfigError as e:
        raise UsageError(str(e)) from None
    except RigFaultError as e:
        # the force interlock's trip is how "unstable" shows: keep what the run showed
        if e.partial is not None and e.partial[0].get("/servo/tick"):
            e.run = Run(cfg, summarize(cfg, *e.partial), e.partial[0], None)
        raise
    summary = (summarizer.summary(facts) if summarizer is not None
               else summarize(cfg, messages, facts))
    if out_dir is not None:
        part = out_dir / "summary.json.part"  # whole or absent: a full disk leaves no torn one
        try:
            part.write_text(json.dumps(summary, indent=2) + "\n")
            part.replace(out_dir / "summary.json")
        except OSError as e:
            part.unlink(missing_ok=True)
            raise UsageError(f"rig run: cannot write {out_dir / 'summary.json'}: "
                             f"{e.strerror or e}") from None
    return Run(cfg, summary, None if summarizer is not None else messages, out_dir)


def load(path: str | Path) -> Run:
    """A run, from its folder (run.mcap and summary.json, as `rig run --out` writes them,
    or the run.mcap.part a killed run left) or its .mcap file; a log without summary.json
    beside it gets its summary computed from the log, less the figures of the machine it
    ran on (wall time, memory, lateness: None)."""
    from rig.report import ReportError, open_run

    try:
        mcap, messages, cfg, summary, _, _ = open_run(path)
    except ReportError as e:
        raise UsageError(f"rig.load: {e}") from None
    if summary is None:
        summary = _summary_of_log(cfg, messages)
    return Run(cfg, summary, messages, mcap.parent, mcap=mcap)


def _summary_of_log(cfg: RigConfig, messages: dict) -> dict:
    from rig.summary import summarize

    ticks = sum(len(m["k"]) for _, m in messages.get("/servo/tick", []))
    facts = {"sim_time_s": ticks * cfg.servo.period_s, "wall_time_s": 0.0}
    s = summarize(cfg, messages, facts)
    s["wall_time_s"] = None
    return s


def _pandas(who: str) -> Any:
    try:
        import pandas
    except ImportError as e:
        raise UsageError(f"{who} needs pandas, which comes with the analysis extra ({e}); "
                         f"install it with {ANALYSIS_EXTRA}") from None
    return pandas


def _seconds(name: str, values: Any) -> tuple[str, Any]:
    """A nanosecond column as seconds (t_ns -> t_s); a negative stamp (no sample) is NaN."""
    import numpy as np

    v = np.asarray(values)
    return name[:-3] + "_s", np.where(v >= 0, v * 1e-9, np.nan)


@dataclass
class Run:
    """One rig run: its summary (summary.json's mapping), its resolved config, its
    channels and their messages. path: the folder its files are in (None: kept in
    memory only). kept: the messages, if they are held in memory (None: read from the
    log when first asked for)."""

    config: RigConfig
    summary: dict
    kept: dict[str, list[tuple[int, dict]]] | None = field(default=None, repr=False)
    path: Path | None = None
    mcap: Path | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.mcap is None and self.path is not None and (self.path / "run.mcap").is_file():
            self.mcap = self.path / "run.mcap"

    @property
    def messages(self) -> dict[str, list[tuple[int, dict]]]:
        """Every message by topic, {topic: [(log time ns, message)]}: a run with a log
        kept none while it ran, so they are read from it the first time (and then held)."""
        if self.kept is None:
            from rig.recorder import read_channels

            self.kept = read_channels(self.mcap) if self.mcap is not None else {}
        return self.kept

    def __repr__(self) -> str:
        from rig.summary import law_title

        s = self.summary
        where = f", {self.path}" if self.path is not None else ", in memory"
        return (f"Run({s['experiment']}, mode {s['mode']}, {law_title(self.config)}, "
                f"{s['clock']} clock, {s['sim_time_s']:.1f} s simulated{where})")

    @property
    def channels(self) -> dict[str, ChannelSchema]:
        """Every channel of the run, by topic, with its encoding and schema (those of the
        log file for a loaded run, those the recorder writes for a new one)."""
        from rig.recorder import channel_schemas, read_schemas

        if self.mcap is not None:
            return read_schemas(self.mcap)
        return channel_schemas()

    def frame(self, name: str) -> pd.DataFrame:
        """One channel as a DataFrame: one row per sample (a batched channel's arrays
        flattened, in time order), one column per field; the nanosecond stamps become
        seconds (t_ns -> t_s, sample_ns -> sample_s), a negative stamp NaN."""
        pandas = _pandas("Run.frame")
        from rig.summary import concat
        from shared.telemetry import BY_TOPIC

        if name not in self.messages and name not in BY_TOPIC:
            raise UsageError(f"Run.frame: no channel {name!r}; channels: "
                             + ", ".join(sorted(set(self.messages) | set(BY_TOPIC))))
        msgs = self.messages.get(name, [])
        ch = BY_TOPIC.get(name)
        batched = ch.batched if ch is not None else (
            bool(msgs) and all(isinstance(v, list) for v in msgs[0][1].values()))
        if batched:
            cols: dict[str, Any] = concat(self.messages, name)
        else:
            keys = list(ch.fields) if ch is not None else []
            for _, m in msgs:
                keys += [k for k in m if k not in keys]
            cols = {k: [m.get(k) for _, m in msgs] for k in keys}
        if not cols and ch is not None:
            cols = {k: [] for k in ch.fields}
        data = dict(_seconds(k, v) if k.endswith("_ns") else (k, v) for k, v in cols.items())
        return pandas.DataFrame(data)

    def report(self, out: str | Path | None = None) -> list[Path]:
        """The run's figures as PNGs and an index.html (as `rig report`) into out (default:
        the run's folder's report/; a run kept in memory needs out); returns the paths."""
        from rig.report import ReportError, run_data, write_report

        try:
            if self.mcap is not None:
                return write_report(self.mcap, out)
            return write_report(run_data(self.config, self.summary, self.messages), out)
        except ReportError as e:
            raise UsageError(f"rig report: {e}") from None


# --- benches and sweeps --------------------------------------------------------------


@dataclass
class BenchOutcome:
    """A bench's rows, its Markdown table and findings, and the files it wrote."""

    rows: list[dict]
    table: str
    findings: list[str]
    written: list[Path]


def run_bench(kind: str, *, contacts: int | None = None,
              force_rates: Sequence[float] | None = None, cycles: int = 3,
              clock: str = "inline", seed: int = 1,
              set: Mapping[str, Any] | Iterable[str] | None = None,  # noqa: A002
              config: Sequence[str | Path] = (), out: str | Path | None = None,
              tick: Callable[[], None] | None = None) -> BenchOutcome:
    """`rig bench modes` or `rig bench transition`: check every run it would make, run
    them, and (out given) write KIND.json, .csv, .md and the figures there."""
    from host.trajectory import TrajectoryError
    from rig import bench

    who = f"rig bench {kind}"
    if contacts is None:
        contacts = bench.default_contacts(clock)
    if clock not in CLOCKS:
        raise UsageError(f"{who}: unknown clock {clock!r}; valid: " + ", ".join(CLOCKS))
    sets = [*_overrides(set), f"run.clock={clock}"]
    try:
        # refuse a bad config or set, and any run the bench would make that cannot run,
        # before the first run
        if kind == "modes":
            for mode, rate in bench.modes_plan(force_rates):
                at = "" if rate is None else f" at {rate:g} Hz"
                checked_plan(bench.mode_config(mode, rate, sets, config),
                             f"{who}: mode {mode}{at}")
        else:
            for speed in ("low", "high"):
                checked_plan(layered_run_config("wall-transition", None, config, overrides=[
                    *sets, f"task.speed={speed}", f"task.cycles={cycles}"]),
                    f"{who}: {speed} speed")
    except ConfigError as e:
        raise UsageError(str(e)) from None

    def runner(cfg: RigConfig) -> tuple[dict, dict]:
        return _runner(cfg)(cfg, None)

    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        make_out(out_dir, who)
    written: list[Path] = []
    try:
        if kind == "modes":
            results = bench.bench_modes(runner, contacts, seed, force_rates, sets, config,
                                        tick)
            rows = bench.mode_rows(results)
            table, findings = bench.modes_markdown(rows), bench.mode_findings(rows)
            if out_dir is not None:
                from rig.bench_plots import save_mode_plots

                written = list(save_mode_plots(results, out_dir))
        else:
            rows = bench.bench_transition(runner, seed, sets, config, tick, cycles)
            table, findings = bench.transition_markdown(rows), bench.transition_findings(rows)
            if out_dir is not None:
                from rig.bench_plots import save_transition_plot

                written = [save_transition_plot(rows, out_dir)]
    except TrajectoryError as e:  # a contact's own jitter (checked above otherwise)
        raise UsageError(f"{who}: {e}") from None
    if out_dir is not None:
        (out_dir / f"{kind}.json").write_text(json.dumps(rows, indent=2) + "\n")
        bench.write_csv(rows, out_dir / f"{kind}.csv")
        (out_dir / f"{kind}.md").write_text(table + "\n\n"
                                            + "\n".join(f"- {f}" for f in findings) + "\n")
        written = [out_dir / f"{kind}.json", out_dir / f"{kind}.csv", out_dir / f"{kind}.md",
                   *written]
    return BenchOutcome(rows, table, findings, written)


def _frame_of(rows: list[dict], who: str) -> pd.DataFrame:
    """Rows as a DataFrame, nested mappings as dotted columns (sample_delay_s.p50)."""
    return _pandas(who).json_normalize(rows)


def bench_modes(contacts: int | None = None, force_rates: Sequence[float] | None = None, *,
                clock: str = "inline", seed: int = 1,
                set: Mapping[str, Any] | Iterable[str] | None = None,  # noqa: A002
                config: Sequence[str | Path] = (), out: str | Path | None = None
                ) -> pd.DataFrame:
    """`rig bench modes`: the integration modes over `contacts` jittered contacts each
    (None: 20, or 8 under the wall clock, whose runs take real time), one row per mode
    (and force rate); out given, its files are written there too."""
    _pandas("rig.bench_modes")
    res = run_bench("modes", contacts=contacts, force_rates=force_rates, clock=clock,
                    seed=seed, set=set, config=config, out=out)
    return _frame_of(res.rows, "rig.bench_modes")


def bench_transition(*, cycles: int = 3, clock: str = "inline", seed: int = 1,
                     set: Mapping[str, Any] | Iterable[str] | None = None,  # noqa: A002
                     config: Sequence[str | Path] = (), out: str | Path | None = None
                     ) -> pd.DataFrame:
    """`rig bench transition`: direct switch against transition control over zeta and
    speed, `cycles` cycles each (the thesis's records show three), one row per run; out
    given, its files are written there too."""
    _pandas("rig.bench_transition")
    res = run_bench("transition", cycles=cycles, clock=clock, seed=seed, set=set,
                    config=config, out=out)
    return _frame_of(res.rows, "rig.bench_transition")


def sweep(spec: str | Path, out: str | Path | None = None, *, workers: int | None = None,
          scheduler: str | None = None, logs: bool = False) -> pd.DataFrame:
    """`rig sweep SPEC.toml`: every point of the spec not yet done in out (default
    runs/sweep-SPEC), then the results table (results.csv's rows) as a DataFrame."""
    from rig import sweep as sweeps

    pandas = _pandas("rig.sweep")
    if scheduler is not None:
        try:
            sweeps.require_cluster()
        except ConfigError as e:
            raise UsageError(f"rig sweep: {e}") from None
    try:
        s = sweeps.load_spec(spec)
        out_dir = Path(out or f"runs/sweep-{Path(spec).stem}")
        sweeps.run_sweep(s, out_dir, workers, scheduler, logs)
    except ConfigError as e:
        raise UsageError(str(e)) from None
    rows, _ = sweeps.table(s, out_dir)
    return pandas.DataFrame(rows)
