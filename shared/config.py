"""Reading a rig config: files and --set values laid over the defaults of
shared/config_model.py, into a RigConfig. Loading is strict, so a typo in a key or a unit
never runs silently with a default in its place, and every error is one line naming the
file (or flag) and the key."""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from shared.config_model import RigConfig

__all__ = ["CONFIG_DIR", "DEFAULTS_FILE", "ConfigError", "RigConfig", "config_from_log",
           "json_schema", "layer", "load_config", "run_config", "parse_toml", "read_text_bounded"]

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


def _where_key(loc: tuple[Any, ...]) -> str:
    """A pydantic error location as the config's dotted key: ('servo', 'fv', 1) is
    servo.fv[1]."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


_TYPES = {"float_type": "a number", "int_type": "an integer", "bool_type": "a boolean",
          "string_type": "a string", "list_type": "a list", "model_type": "a table",
          "model_attributes_type": "a table", "dict_type": "a table"}
_BOUNDS = {"greater_than_equal": (">=", "ge"), "greater_than": (">", "gt"),
           "less_than_equal": ("<=", "le"), "less_than": ("<", "lt")}


def _wording(error: Mapping[str, Any]) -> str:
    """What is wrong with one value, in the words of the one-line error contract."""
    kind, value, ctx = error["type"], error.get("input"), error.get("ctx") or {}
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "float_type" and isinstance(value, int) and not isinstance(value, bool):
        return f"{value} is too large for a number"
    if kind in _TYPES:
        return f"expected {_TYPES[kind]}, got {_got(value)}"
    if kind == "finite_number":
        return f"must be finite, got {value}"
    if kind in _BOUNDS:
        rel, name = _BOUNDS[kind]
        if isinstance(ctx[name], float) and isinstance(value, int):
            value = float(value)  # a number key: the int given is read as a float
        return f"must be {rel} {ctx[name]}, got {value}"
    if kind == "too_short" and ctx.get("actual_length") == 0 and ctx.get("min_length") == 1:
        return "must not be empty"
    if kind in ("too_short", "too_long"):
        want = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        return f"expected {want} items, got {ctx.get('actual_length')}"
    if kind == "literal_error":
        valid = ", ".join(sorted(re.findall(r"'([^']*)'", ctx.get("expected", ""))))
        return f"{value!r} is not one of {valid}"
    if kind == "value_error" and "error" in ctx:
        return str(ctx["error"])
    return str(error.get("msg", kind))


def _fixed_length_lists() -> frozenset[str]:
    """The dotted keys of the lists whose length is declared (the rest the user chooses)."""
    out: set[str] = set()

    def walk(model: type[Any], prefix: str) -> None:
        for name, f in model.model_fields.items():
            sub = f.annotation
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                walk(sub, f"{prefix}{name}.")
            elif any(type(m).__name__ == "MaxLen" for m in f.metadata):
                out.add(f"{prefix}{name}")

    walk(RigConfig, "")
    return frozenset(out)


_FIXED_LENGTH = _fixed_length_lists()


def _wrong_length(data: Any, loc: tuple[Any, ...]) -> str | None:
    """The error of a fixed-length list on loc's path whose length is wrong: it comes
    before any error in its items (pydantic reports the items first)."""
    node, default = data, RigConfig().model_dump()
    for i, part in enumerate(loc):
        if (isinstance(node, list) and isinstance(default, list) and len(node) != len(default)
                and _where_key(tuple(p for p in loc[:i] if isinstance(p, str))) in _FIXED_LENGTH):
            return f"{_where_key(loc[:i])}: expected {len(default)} items, got {len(node)}"
        try:
            node, default = node[part], default[part]
        except (KeyError, IndexError, TypeError):
            return None
    return None


def _config_error(e: ValidationError, where: str, data: Any) -> ConfigError:
    """The first of a ValidationError's errors as one line: where (the file or flag), the
    key and what is wrong. A check across keys (at the model's root) names its keys; a
    range or a choice names the list, not the item."""
    error = e.errors(include_url=False)[0]
    loc = tuple(error["loc"])
    length = _wrong_length(data, loc)
    if length is not None:
        return ConfigError(f"{where}{length}")
    if error["type"] in _BOUNDS or error["type"] == "literal_error":
        loc = tuple(p for p in loc if isinstance(p, str))
    key = _where_key(loc)
    if not key:
        return ConfigError(_wording(error))
    return ConfigError(f"{where}{key}: {_wording(error)}")


def _validate(data: Mapping[str, Any], where: str, *, whole: bool) -> RigConfig:
    try:
        return RigConfig.model_validate(data, context={"layer": not whole})
    except ValidationError as e:
        raise _config_error(e, where, data) from None


def _lay(base: dict[str, Any], update: Mapping[str, Any]) -> None:
    """update's values over base's, table by table (a plug-in's parameter table too)."""
    for k, v in update.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _lay(base[k], v)
        else:
            base[k] = v


def layer(base: RigConfig | None = None, files: Iterable[str | Path] = (),
          overrides: Iterable[str] = (), flags: Iterable[tuple[str, str]] = (),
          values: Mapping[str, Any] | None = None, where: str = "") -> RigConfig:
    """The one way a config is made: base (the defaults if None), then each TOML file in
    order, then each (flag, ``key=value``) of flags (a command-line flag that sets a key:
    its errors name the flag the user typed), then each ``key=value`` override, then
    values (dotted key -> Python value, errors prefixed by where); then the checks that
    span several keys. Each layer is validated on its own, so an error names the layer
    that made it."""
    layers: list[tuple[str, dict[str, Any]]] = []
    for f in files:
        path = Path(f)
        layers.append((f"{path}: ", _read_toml(path)))
    for flag, item in flags:
        layers.append((f"{flag}: ", _nest(*_parse_override(item))))
    for item in overrides:
        layers.append(("--set ", _nest(*_parse_override(item))))
    for k, v in (values or {}).items():
        layers.append((where, _nest(k, v)))
    data = base.model_dump() if base is not None else {}
    for where_, raw in layers:
        checked = _validate(raw, where_, whole=False)
        _lay(data, checked.model_dump(exclude_unset=True))
    return _validate(data, "", whole=True)


def load_config(files: Iterable[str | Path] = (), overrides: Iterable[str] = (),
                flags: Iterable[tuple[str, str]] = ()) -> RigConfig:
    """The defaults with files, flags and overrides laid over them (see layer)."""
    return layer(None, files, overrides, flags)


def run_config(experiment: str | None = None, mode: int | None = None,
               files: Iterable[str | Path] = (), flags: Iterable[tuple[str, str]] = (),
               overrides: Iterable[str] = ()) -> RigConfig:
    """The config of a run, layered as every `rig` command layers it (rig run and config
    show, sweeps, benches): defaults < the named experiment (config/experiments) < the
    mode (config/modes) < files < flags < overrides. Experiment and mode are taken by
    name only, so "../rig" cannot reach a file outside those folders."""
    layers: list[Path] = []
    if experiment is not None:
        known = sorted(p.stem for p in (CONFIG_DIR / "experiments").glob("*.toml"))
        if experiment not in known:
            raise ConfigError(f"experiment: unknown experiment {experiment!r}; valid: "
                              + ", ".join(known))
        layers.append(CONFIG_DIR / "experiments" / f"{experiment}.toml")
    if mode is not None:
        modes = sorted(int(p.stem[4:]) for p in (CONFIG_DIR / "modes").glob("mode*.toml")
                       if p.stem[4:].isdigit())
        if isinstance(mode, bool) or mode not in modes:
            raise ConfigError(f"mode: unknown mode {mode!r}; valid: "
                              + ", ".join(map(str, modes)))
        layers.append(CONFIG_DIR / "modes" / f"mode{mode}.toml")
    return layer(None, [*layers, *files], overrides, flags)


def config_from_log(stored: Mapping[str, Any]) -> tuple[RigConfig, list[str]]:
    """The typed config of a recorded run from the plain data its log stores (rig.recorder
    writes cfg.model_dump()), and the keys it had to leave out. Read leniently, so a log
    written by an older rig still opens: a key added since takes its default, and a key
    since renamed or dropped (or a value no longer in range) is left out, its default in
    its place, and named in the list. The checks across keys are not made again (the run
    passed them when it ran)."""
    data = copy.deepcopy(dict(stored))
    dropped: list[str] = []
    while True:
        try:
            return RigConfig.model_validate(data, context={"layer": True}), dropped
        except ValidationError as e:
            loc = [p for p in e.errors(include_url=False)[0]["loc"] if isinstance(p, str)]
        node = data
        for part in loc[:-1]:
            node = node.get(part) if isinstance(node, dict) else None
        if not loc or not isinstance(node, dict) or loc[-1] not in node:
            raise ConfigError(f"the log's config cannot be read: {'.'.join(loc)}")
        del node[loc[-1]]
        dropped.append(".".join(loc))


def _inline_refs(node: Any, defs: Mapping[str, Any]) -> Any:
    """node with every "$ref" to defs replaced by the definition (each table is one key
    of the file, so the schema reads as the file does)."""
    if isinstance(node, dict):
        if "$ref" in node:
            target = dict(defs[node["$ref"].rsplit("/", 1)[-1]])
            extra = {k: v for k, v in node.items() if k != "$ref"}
            return _inline_refs({**target, **extra}, defs)
        return {k: _inline_refs(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline_refs(v, defs) for v in node]
    return node


def json_schema() -> dict[str, Any]:
    """A JSON Schema (2020-12) of a rig config file, from RigConfig: every key optional (a
    file lays itself over the defaults), with its type, default, range, choices, unit and
    doc; unknown keys are refused, as load_config refuses them. Checks that span several
    keys (RigConfig._check_together) and the import of a plug-in are the loader's alone."""
    raw = RigConfig.model_json_schema()
    schema = _inline_refs({k: v for k, v in raw.items() if k != "$defs"}, raw.get("$defs", {}))
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "dpram-rig config (config/rig.toml and files laid over it)"
    return schema
