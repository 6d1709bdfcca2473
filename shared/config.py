"""One schema for every rig config: the defaults file declares the keys and their types,
this module adds the ranges. Loading is strict, so a typo in a key or a unit never runs
silently with a default in its place."""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from shared.inject import InjectError, parse_injection

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
DEFAULTS_FILE = CONFIG_DIR / "rig.toml"


class ConfigError(ValueError):
    """A config problem, worded as one line that names the file and the key (at most
    MAX_ERROR_CHARS of it: a line that quotes a huge input is cut in the middle)."""

    def __init__(self, message: str = "") -> None:
        line = " ".join(str(message).split())
        if len(line) > MAX_ERROR_CHARS:  # its start (where, the key) and end (what is wrong)
            cut = len(line) - MAX_ERROR_CHARS + 40
            line = f"{line[:MAX_ERROR_CHARS - 160]} [{cut} characters cut] {line[-120:]}"
        super().__init__(line)


# Bounds on what is read: a rig config is a few kB and nests four tables deep; input far
# past these is not one (`--config /dev/zero`, a generated file) and is refused in one
# line before it can fill the memory or the stack.
MAX_FILE_BYTES = 1 << 20
MAX_SET_BYTES = 1 << 16
MAX_DEPTH = 16
MAX_ERROR_CHARS = 400


def _depth(value: Any) -> int:
    """How deep tables and lists nest in value (a scalar is 0), without recursion."""
    deepest, todo = 0, [(value, 0)]
    while todo:
        v, d = todo.pop()
        if isinstance(v, dict):
            todo.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            todo.extend((x, d + 1) for x in v)
        else:
            deepest = max(deepest, d)
            continue
        deepest = max(deepest, d + 1)
        if deepest > MAX_DEPTH:
            break
    return deepest


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML text as a table, its nesting bounded by MAX_DEPTH (tomllib recurses once per
    level: thousands of levels would end in a RecursionError)."""
    try:
        raw = tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{where}: nested too deeply (more than {MAX_DEPTH} levels of "
                          "tables and lists)") from None
    if _depth(raw) > MAX_DEPTH:
        raise ConfigError(f"{where}: nested too deeply (more than {MAX_DEPTH} levels of "
                          "tables and lists)")
    return raw


def read_text_bounded(path: Path, what: str = "config file") -> str:
    """A TOML file's text, at most MAX_FILE_BYTES of it read (a device or a huge file is
    refused after that much, not read to the end)."""
    with path.open("rb") as f:
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: larger than {MAX_FILE_BYTES >> 20} MiB: not a {what}")
    return data.decode()


# Ranges: key -> (low, high, low_inclusive). None means unbounded. Lists are checked
# element by element.
_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "plant.arm.p1": (0.0, None, False),
    "plant.arm.p2": (0.0, None, False),
    "plant.arm.p3": (0.0, None, True),
    "plant.arm.l1": (0.0, None, False),
    "plant.arm.l2": (0.0, None, False),
    "plant.friction.viscous": (0.0, None, True),
    "plant.friction.coulomb": (0.0, None, True),
    "plant.friction.smoothing_rad_s": (0.0, None, False),
    "plant.motor.torque_limit": (0.0, None, False),
    "plant.motor.speed_limit_rev_s": (0.0, None, False),
    "plant.resolver.counts_per_rev": (1, None, True),
    "plant.integration.step_s": (1e-7, 1e-3, True),
    "plant.wall.alpha_rad": (-1.0, 1.0, True),
    "plant.wall.d_believed_m": (0.0, None, False),
    "plant.wall.zeta_m": (0.0, 0.05, True),
    "plant.cylinder.radius_m": (0.0, None, False),
    "plant.contact.stiffness": (0.0, None, False),
    "plant.contact.exponent": (1.0, 2.0, True),
    "plant.contact.damping_s_per_m": (0.0, None, True),
    "plant.contact.loss_gap_m": (0.0, None, True),
    "plant.contact.slip_smoothing_m_s": (0.0, None, False),
    "plant.surface_finish.burr_height_m": (0.0, 1e-3, True),
    "plant.surface_finish.burr_width_m": (0.0, None, False),
    "plant.surface_finish.burr_spacing_m": (0.0, None, False),
    "plant.surface_finish.burr_span_m": (0.0, None, True),
    "plant.tool.finishing_mode": (0, 2, True),
    "plant.tool.friction_coefficient": (0.0, 2.0, True),
    "plant.tool.grinding_coefficient_mode1": (0.0, 5.0, True),
    "plant.tool.grinding_coefficient_mode2": (0.0, 5.0, True),
    "plant.tool.speed_rpm": (0.0, 60000.0, True),
    "plant.tool.stall_force_N": (0.0, None, False),
    "plant.tool.unbalance_N": (0.0, None, True),
    "plant.tool.unbalance_2x_N": (0.0, None, True),
    "plant.tool.bearing_runout_m": (0.0, 1e-4, True),
    "plant.tool.bearing_freq_hz": (0.0, None, True),
    "plant.tool.mount_mass_kg": (0.0, 1.5, True),
    "plant.tool.mount_stiffness_N_m": (0.0, None, False),
    "plant.tool.mount_damping_N_s_m": (0.0, None, True),
    "plant.sensor.tip_offset_m": (0.0, None, True),
    "plant.sensor.tool_weight_N": (0.0, None, True),
    "plant.sensor.analog_cutoff_hz": (1.0, None, True),
    "plant.sensor.noise_v": (0.0, None, True),
    "plant.sensor.adc_bits": (4, 24, True),
    "plant.sensor.adc_range_v": (0.0, None, False),
    "plant.sensor.warmup_time_constant_s": (0.0, None, False),
    "task.cycles": (1, 1000, True),
    "task.force_N": (0.0, 150.0, True),
    "task.torque_margin": (0.0, 1.0, False),
    "task.min_sin_q2": (0.0, 1.0, True),
    "task.wall.speed_low_mps": (0.0, 1.0, False),
    "task.wall.speed_high_mps": (0.0, 1.0, False),
    "task.wall.high_speed_time_scale": (0.0, 10.0, False),
    "task.wall.segment_times_s": (0.0, 100.0, False),
    "task.wall.standoff_m": (0.0, 0.2, False),
    "task.wall.preload_depth_m": (0.0, 0.02, True),
    "task.wall.preload_s": (0.0, 10.0, False),
    "task.cylinder.preload_depth_m": (0.0, 0.02, True),
    "task.cylinder.preload_s": (0.0, 10.0, False),
    "task.cylinder.speed_low_mps": (0.0, 1.0, False),
    "task.cylinder.speed_high_mps": (0.0, 1.0, False),
    "task.cylinder.high_speed_time_scale": (0.0, 10.0, False),
    "task.cylinder.segment_times_s": (0.0, 100.0, False),
    "task.cylinder.standoff_m": (0.0, 0.2, False),
    "task.free1.move_s": (0.0, 100.0, False),
    "task.free1.hold_s": (0.0, 100.0, True),
    "task.free2.radius_m": (0.0, 1.0, False),
    "task.free2.period_s": (0.0, 100.0, False),
    "mode.number": (1, 5, True),
    "servo.period_s": (1e-4, 0.1, True),
    "servo.compute_time_s": (0.0, 0.1, False),
    "servo.fv": (0.0, None, True),
    "servo.lambda_p": (0.0, None, True),
    "servo.adaptation_gain": (0.0, None, True),
    "servo.beta0": (0.0, None, True),
    "servo.lambda_tn": (0.0, None, True),
    "servo.sign_boundary_rad_s": (0.0, 10.0, True),
    "servo.impact_threshold_N": (0.0, None, False),
    "servo.stable_contact_N": (0.0, None, True),
    "servo.transition_depth_m": (0.0, 0.02, True),
    "servo.stable_contact_s": (0.0, 10.0, True),
    "servo.force_integral_gain": (0.0, None, True),
    "servo.xi0": (0.0, 5.0, True),
    "servo.gamma_f": (0.0, None, True),
    "servo.velocity_lsb_rad_s": (0.0, 1.0, True),
    "servo.saturation_trip_s": (0.0, 10.0, False),
    "servo.safe_stop_hold_s": (0.0, 10.0, True),
    "servo.stale_field_s": (0.0, 10.0, False),
    "force_dsp.rate_hz": (1.0, 20000.0, True),
    "force_dsp.block_length": (1, 1024, True),
    "force_dsp.compute_time_s": (0.0, 0.01, True),
    "force_dsp.bias_samples": (1, 100000, True),
    "force_dsp.phase_s": (0.0, 1.0, True),
    "force_dsp.safety_limit_N": (0.0, None, False),
    "host.poll_period_s": (1e-6, 0.1, True),
    "host.forward_time_s": (0.0, 0.1, True),
    "host.filter_length": (1, 1024, True),
    "host.contact_threshold_N": (0.0, None, False),
    "impact.cut_distance_m": (0.0, 0.05, False),
    "impact.window_s": (0.0, 10.0, False),
    "impact.friction_coefficient": (0.0, 2.0, True),
    "impact.speeds_mps": (0.0, 2.0, False),
    "impact.angles_deg": (0.0, 90.0, False),
    "run.seed": (0, 2**63 - 1, True),
    # below the 60 s a processor waits for a peer (shared.process.WAIT_S), which would
    # otherwise give up first and be blamed for the hang
    "run.watchdog_s": (0.0, 50.0, False),
    "run.dsp_watchdog_s": (0.0, 50.0, False),
    "run.duration_s": (0.0, None, True),
    "wall.plant_chunk_s": (1e-6, 0.1, True),
    "wall.spin_s": (0.0, 0.01, True),
    "wall.start_delay_s": (0.0, 10.0, True),
}

_CHOICES: dict[str, frozenset[str]] = {
    "plant.contact.surface": frozenset({"wall", "cylinder", "none"}),
    "run.clock": frozenset({"virtual", "wall", "inline"}),
    "task.kind": frozenset({"wall", "cylinder", "free-motion-1", "free-motion-2"}),
    "task.speed": frozenset({"low", "high"}),
    "task.elbow": frozenset({"up", "down"}),
    "servo.control": frozenset({"transition", "direct"}),
    "servo.direct_switch": frozenset({"planned", "impact"}),
    "servo.motion_law": frozenset({"adaptive", "computed-torque"}),
    "servo.tangential_model": frozenset({"against", "along"}),
    "impact.elbows": frozenset({"up", "down"}),
}

# Keys that name a plug-in class by import path "module.path:Name" (shared/plugins.py), or
# one of the built-in names listed there. The form is checked here; the import, at start-up.
_PLUGIN_KEYS = frozenset({"servo.law", "force_dsp.filter", "host.filter"})
# Tables whose keys the plug-in named beside them declares (its Params), checked at start-up.
_FREE_TABLES = frozenset({"servo.law_params", "force_dsp.filter_params", "host.filter_params"})

# Lists whose length the user chooses; every other list keeps the default's length.
_FREE_LENGTH = frozenset({"impact.speeds_mps", "impact.angles_deg", "impact.elbows",
                          "inject.events"})
# Free-length lists that may be empty, with the type of their items.
_MAY_BE_EMPTY = {"inject.events": ""}


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return parse_toml(read_text_bounded(path), str(path))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a config file") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config file: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a TOML file: byte {e.start} is not UTF-8 text"
                          ) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: TOML syntax error: {e}") from None


def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "number"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "list"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def _got(v: Any) -> str:
    """The type of v, and v itself when it is a short scalar (the user sees what was read)."""
    if isinstance(v, (list, dict)):
        return _type_name(v)
    text = repr(v)
    return f"{_type_name(v)} {text}" if len(text) <= 40 else _type_name(v)


def _coerce_scalar(where: str, key: str, default: Any, value: Any) -> Any:
    """Check one scalar against its default's type; ints are accepted for floats."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}{key}: expected a boolean, got {_got(value)}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}{key}: expected an integer, got {_got(value)}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}{key}: expected a number, got {_got(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise ConfigError(f"{where}{key}: {value} is too large for a number") from None
        if not math.isfinite(value):
            raise ConfigError(f"{where}{key}: must be finite, got {value}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}{key}: expected a string, got {_got(value)}")
        return value
    raise ConfigError(f"{where}{key}: unsupported default type")  # pragma: no cover


def _check_plugin(where: str, key: str, value: str) -> None:
    from shared.plugins import BUILTIN_FILTERS, is_import_path

    names = BUILTIN_FILTERS.get(key.split(".")[0], {}) if key != "servo.law" else {}
    if value in names or is_import_path(value):
        return
    choices = (", ".join(sorted(names)) + " or ") if names else ""
    raise ConfigError(f"{where}{key}: expected {choices}an import path 'module.path:Name', "
                      f"got {value!r}")


def _free_value(where: str, key: str, value: Any) -> Any:
    """A value of a plug-in's parameter table: a TOML scalar or a list of them."""
    if isinstance(value, list):
        return [_free_value(where, f"{key}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}{key}: must be finite, got {value}")
    if not isinstance(value, (bool, int, float, str)):
        raise ConfigError(f"{where}{key}: expected a number, boolean, string or list, got "
                          f"{_got(value)}")
    return value


def _check_range(where: str, key: str, value: Any) -> None:
    if key in _PLUGIN_KEYS:
        _check_plugin(where, key, value)
    if key == "inject.events":
        for text in value:
            try:
                parse_injection(text, f"{where}{key}:")
            except InjectError as e:
                raise ConfigError(str(e)) from None
    if key in _CHOICES:
        items = value if isinstance(value, list) else [value]
        for item in items:
            if item not in _CHOICES[key]:
                valid = ", ".join(sorted(_CHOICES[key]))
                raise ConfigError(f"{where}{key}: {item!r} is not one of {valid}")
    if key not in _RANGES:
        return
    lo, hi, lo_inclusive = _RANGES[key]
    items = _flatten(value) if isinstance(value, list) else [value]
    for item in items:
        if lo is not None and (item < lo or (item == lo and not lo_inclusive)):
            rel = ">=" if lo_inclusive else ">"
            raise ConfigError(f"{where}{key}: must be {rel} {lo}, got {item}")
        if hi is not None and item > hi:
            raise ConfigError(f"{where}{key}: must be <= {hi}, got {item}")


def _flatten(value: list[Any]) -> Iterable[Any]:
    for v in value:
        if isinstance(v, list):
            yield from _flatten(v)
        else:
            yield v


def _coerce(where: str, key: str, default: Any, value: Any) -> Any:
    if isinstance(default, list):
        if not isinstance(value, list):
            raise ConfigError(f"{where}{key}: expected a list, got {_got(value)}")
        if key in _FREE_LENGTH:
            if not value and key not in _MAY_BE_EMPTY:
                raise ConfigError(f"{where}{key}: must not be empty")
            proto = _MAY_BE_EMPTY[key] if key in _MAY_BE_EMPTY else default[0]
            out = [_coerce(where, f"{key}[{i}]", proto, v) for i, v in enumerate(value)]
        else:
            if len(value) != len(default):
                raise ConfigError(
                    f"{where}{key}: expected {len(default)} items, got {len(value)}"
                )
            out = [_coerce(where, f"{key}[{i}]", d, v) for i, (d, v) in
                   enumerate(zip(default, value, strict=True))]
        return out
    if isinstance(default, dict):  # pragma: no cover - tables are merged, not coerced
        raise ConfigError(f"{where}{key}: expected a table")
    return _coerce_scalar(where, key, default, value)


def _merge(where: str, base: dict[str, Any], update: Mapping[str, Any], prefix: str) -> None:
    for k, v in update.items():
        key = f"{prefix}{k}"
        if k not in base:
            raise ConfigError(f"{where}{key}: unknown key")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{where}{key}: expected a table, got {_got(v)}")
            if key in _FREE_TABLES:
                for name, item in v.items():
                    base[k][name] = _free_value(where, f"{key}.{name}", item)
                continue
            _merge(where, base[k], v, f"{key}.")
        else:
            value = _coerce(where, key, base[k], v)
            _check_range(where, key, value)
            base[k] = value


def _parse_override(item: str) -> tuple[str, Any]:
    if len(item) > MAX_SET_BYTES:
        raise ConfigError(f"--set {item[:40]}...: longer than {MAX_SET_BYTES >> 10} KiB")
    if "=" not in item:
        raise ConfigError(f"--set {item}: expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {item}: empty key")
    if any(not part.strip() for part in key.split(".")):
        raise ConfigError(f"--set {item}: malformed key {key!r} (an empty part between dots)")
    try:
        value = parse_toml(f"v = {raw}", f"--set {key}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string: --set plant.contact.surface=cylinder
    return key, value


def _nest(key: str, value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    node = out
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


_DEFAULTS_CACHE: dict[str, Any] | None = None


def defaults() -> dict[str, Any]:
    """The validated default rig (a fresh copy each call)."""
    global _DEFAULTS_CACHE
    if _DEFAULTS_CACHE is None:
        raw = _read_toml(DEFAULTS_FILE)
        # The defaults validate against their own ranges too.
        checked = copy.deepcopy(raw)
        _merge(f"{DEFAULTS_FILE}: ", checked, raw, "")
        _DEFAULTS_CACHE = checked
    return copy.deepcopy(_DEFAULTS_CACHE)


def load_config(
    files: Iterable[str | Path] = (), overrides: Iterable[str] = (),
    flags: Iterable[tuple[str, str]] = (),
) -> dict[str, Any]:
    """Defaults, then each file in order, then each (flag, ``key=value``) of flags (a
    command-line flag that sets a key: its errors name the flag the user typed), then
    each ``key=value`` override; then the checks that span several keys."""
    cfg = defaults()
    for f in files:
        path = Path(f)
        _merge(f"{path}: ", cfg, _read_toml(path), "")
    for flag, item in flags:
        key, value = _parse_override(item)
        _merge(f"{flag}: ", cfg, _nest(key, value), "")
    for item in overrides:
        key, value = _parse_override(item)
        _merge("--set ", cfg, _nest(key, value), "")
    _check_together(cfg)
    return cfg


def _check_together(cfg: dict[str, Any]) -> None:
    """Values each in range that cannot work together: caught here, by name, rather than
    as a fault (or a silently different run) once the processes are up."""
    limits = cfg["servo"]["joint_limits_rad"]
    for j, (lo, hi) in enumerate(limits):
        if not lo < hi:
            raise ConfigError(f"servo.joint_limits_rad[{j}]: the lower limit {lo} must be "
                              f"below the upper {hi}")
    task, contact = cfg["task"], cfg["plant"]["contact"]
    kind, surface = task["kind"], contact["surface"]
    if kind == "free-motion-1":
        for name in ("home_rad", "target_rad"):
            for j, q in enumerate(task["free1"][name]):
                lo, hi = limits[j]
                if not lo < q < hi:
                    raise ConfigError(
                        f"task.free1.{name}[{j}] = {q} rad is past joint {j + 1}'s limit "
                        f"switches (servo.joint_limits_rad[{j}] = [{lo}, {hi}])")
    # the planner follows plant.contact.surface: without it a cylinder task is a wall run
    if kind == "cylinder" and surface != "cylinder":
        raise ConfigError("task.kind = 'cylinder' needs plant.contact.surface = 'cylinder' "
                          f"(the plan follows that surface), got {surface!r}")
    if "cylinder" in (kind, surface):
        c, r = cfg["plant"]["cylinder"]["center_m"], cfg["plant"]["cylinder"]["radius_m"]
        if math.hypot(c[0], c[1]) <= r:
            raise ConfigError(f"plant.cylinder: the cylinder (centre {c} m, radius {r} m) "
                              "encloses the arm's base axis; the robot works outside it")
    if kind in ("wall", "cylinder"):
        # A-B holds the preload ramp and then the pressing: with one tick the second part
        # would last zero ticks and the planner's quintic would divide by zero
        group = "cylinder" if surface == "cylinder" else "wall"
        g = task[group]
        scale = 1.0 if task["speed"] == "low" else g["high_speed_time_scale"]
        t_ab, period = g["segment_times_s"][2] * scale, cfg["servo"]["period_s"]
        if t_ab < 2 * period:
            raise ConfigError(
                f"task.{group}.segment_times_s[2]: the contact segment A-B lasts {t_ab:g} s "
                f"at {task['speed']} speed, under two servo periods ({2 * period:g} s)")
    if np.linalg.cond(np.array(cfg["plant"]["sensor"]["calibration"])) > 1e12:
        raise ConfigError("plant.sensor.calibration: the matrix is singular (the plant "
                          "inverts it to turn the wrench into gauge volts)")


def _descriptions() -> dict[str, str]:
    """Each key's doc: the comment lines just above it in the defaults file (and a comment
    at the end of its line), which is where config/rig.toml documents every key."""
    out: dict[str, str] = {}
    table, notes = "", []
    for raw in DEFAULTS_FILE.read_text().splitlines():
        line = raw.strip()
        if line.startswith("#"):
            notes.append(line.lstrip("#").strip())
        elif line.startswith("["):
            table, notes = line.strip("[] "), []
        elif "=" in line and not line.startswith(("[", "]", '"')) and line[0].isalpha():
            name = line.split("=", 1)[0].strip()
            tail = line.split("#", 1)[1].strip() if " #" in line else ""
            text = " ".join([*notes, tail]).strip()
            if text:
                out[f"{table}.{name}" if table else name] = text
            notes = []
        elif not line:
            notes = []
    return out


def _value_schema(key: str, default: Any) -> dict[str, Any]:
    """The JSON Schema of one key's value, from its default and the checks above."""
    if isinstance(default, list):
        proto = _MAY_BE_EMPTY.get(key, default[0] if default else "")
        if key in _FREE_LENGTH:
            s: dict[str, Any] = {"type": "array", "items": _value_schema(key, proto)}
            if key not in _MAY_BE_EMPTY:
                s["minItems"] = 1
            return s
        return {"type": "array", "prefixItems": [_value_schema(key, d) for d in default],
                "minItems": len(default), "maxItems": len(default)}
    if isinstance(default, bool):
        s = {"type": "boolean"}
    elif isinstance(default, int):
        s = {"type": "integer"}
    elif isinstance(default, float):
        s = {"type": "number"}
    else:
        s = {"type": "string"}
    if key in _CHOICES:
        s["enum"] = sorted(_CHOICES[key])
    if key in _PLUGIN_KEYS:
        # a built-in name or an import path 'module.path:Name' (checked at start-up)
        s["pattern"] = r"^([A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*|[a-z]+)$"
    if key in _RANGES and s["type"] in ("integer", "number"):
        lo, hi, lo_inclusive = _RANGES[key]
        if lo is not None:
            s["minimum" if lo_inclusive else "exclusiveMinimum"] = lo
        if hi is not None:
            s["maximum"] = hi
    return s


def json_schema() -> dict[str, Any]:
    """A JSON Schema (2020-12) of a rig config file: every key of the defaults, optional
    (a file lays itself over the defaults), with its type, range, choices and the doc
    comment config/rig.toml gives it; unknown keys are refused, as load_config refuses
    them. Checks that span several keys (_check_together) are load_config's alone."""
    docs = _descriptions()

    def table(node: dict[str, Any], prefix: str) -> dict[str, Any]:
        props: dict[str, Any] = {}
        for k, v in node.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict):
                if key in _FREE_TABLES:
                    props[k] = {"type": "object", "description": "the plug-in's own "
                                "parameters (its Params), checked at start-up"}
                else:
                    props[k] = table(v, f"{key}.")
            else:
                props[k] = _value_schema(key, v)
                props[k]["default"] = v
            if key in docs:
                props[k]["description"] = docs[key]
        return {"type": "object", "properties": props, "additionalProperties": False}

    schema = table(defaults(), "")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "dpram-rig config (config/rig.toml and files laid over it)"
    return schema
