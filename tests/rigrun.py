"""Run the inline rig from tests, caching each distinct run for the session."""

from __future__ import annotations

import functools

from rig.inline import run_inline
from rig.summary import concat, summarize
from shared.config import CONFIG_DIR, load_config


@functools.cache
def run(experiment: str | None = None, mode: int | None = None, *overrides: str) -> tuple:
    """(summary, {topic: joined fields}) of one inline run."""
    files = []
    if experiment:
        files.append(CONFIG_DIR / "experiments" / f"{experiment}.toml")
    if mode:
        files.append(CONFIG_DIR / "modes" / f"mode{mode}.toml")
    cfg = load_config(files, ['run.clock="inline"', *overrides])
    messages, facts = run_inline(cfg, None)
    topics = ("/servo/tick", "/plant/truth")
    return summarize(cfg, messages, facts), {t: concat(messages, t) for t in topics}, cfg
