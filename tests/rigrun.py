"""Run the inline rig from tests, caching each distinct run for the session."""

from __future__ import annotations

import functools

from rig.faults import RigFaultError
from rig.inline import run_inline
from rig.summary import concat, summarize
from shared.config import CONFIG_DIR, load_config


@functools.cache
def run(experiment: str | None = None, mode: int | None = None, *overrides: str,
        until_safe_stop: bool = False) -> tuple:
    """(summary, {topic: joined fields}, config) of one inline run; until_safe_stop: a
    run the servo's force interlock stops gives what it showed up to the stop (a bench
    row's figures) instead of raising."""
    files = []
    if experiment:
        files.append(CONFIG_DIR / "experiments" / f"{experiment}.toml")
    if mode:
        files.append(CONFIG_DIR / "modes" / f"mode{mode}.toml")
    cfg = load_config(files, ['run.clock="inline"', *overrides])
    try:
        messages, facts = run_inline(cfg, None)
    except RigFaultError as e:
        if not (until_safe_stop and e.partial is not None and "safety limit" in str(e)):
            raise
        messages, facts = e.partial
    topics = ("/servo/tick", "/plant/truth")
    return summarize(cfg, messages, facts), {t: concat(messages, t) for t in topics}, cfg
