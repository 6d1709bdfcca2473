"""The host's commands to the force DSP (host --command mailbox--> force_dsp;
docs/rig.md, "Boards").
The run-time executive decides how the sensor is sampled, filtered and zeroed; the DSP
learns it from the command before time starts, not from its own copy of the config."""

from __future__ import annotations

from shared.config import RigConfig, layer

# What the host sets on the force DSP.
FORCE_DSP_SETTINGS = ("rate_hz", "sync_with_servo", "phase_s", "filter", "block_length",
                      "filter_params", "bias_samples")


def force_dsp_setup(cfg: RigConfig) -> dict:
    """The host's set-up command for the force DSP: rate, filter (its name or import path,
    length and parameters) and bias."""
    return {"cmd": "setup", **{k: getattr(cfg.force_dsp, k) for k in FORCE_DSP_SETTINGS}}


def apply_force_dsp_setup(cfg: RigConfig, command: dict) -> RigConfig:
    """cfg with the force DSP's settings as the host commanded them."""
    if command.get("cmd") != "setup":
        raise ValueError(f"force_dsp: expected a setup command, got {command.get('cmd')!r}")
    missing = [k for k in FORCE_DSP_SETTINGS if k not in command]
    if missing:
        raise ValueError(f"force_dsp: setup command lacks {', '.join(missing)}")
    return layer(cfg, values={f"force_dsp.{k}": command[k] for k in FORCE_DSP_SETTINGS},
                 where="force_dsp setup command: ")
