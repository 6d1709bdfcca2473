"""Plug-ins: a servo control law or a force filter named in the config by its import path,
"module.path:Name". The loader imports the module like any Python import (so naming a
class in a config runs that module's code) and finds it on this machine's sys.path only:
the rig loads nothing from the network.

Errors are one line naming the config key and what is wrong: a malformed path, a module
that does not import, a missing name, a class that does not implement the interface, or
parameters that do not fit the class's declared Params."""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import types
import typing
from collections.abc import Mapping
from typing import Any

from shared.config import ConfigError

# module.path:Name (Name may be dotted: a class inside a class)
_PATH = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")

# Built-in force filters by their config names; "none" is no filter at all.
BUILTIN_FILTERS: dict[str, dict[str, str | None]] = {
    "force_dsp": {"none": None, "block": "force_dsp.block:BlockAverage"},
    "host": {"none": None, "sliding": "host.filters:SlidingAverage",
             "variable": "host.filters:VariableSlidingAverage"},
}


class PluginError(ConfigError):
    """A plug-in that cannot be loaded or set up, worded as one line."""


def is_import_path(text: str) -> bool:
    """Whether text has the form "module.path:Name"."""
    return bool(_PATH.match(text))


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def load_class(key: str, path: str, interface: type) -> type:
    """The class at path ("module.path:Name"), checked to be a concrete subclass of
    interface. key is the config key that named it, for the error message."""
    where = f"{key} = {path!r}"
    if not is_import_path(path):
        raise PluginError(f"{where}: expected an import path 'module.path:Name'")
    module_name, name = path.split(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name and (module_name == e.name or module_name.startswith(e.name + ".")):
            raise PluginError(f"{where}: no module named {e.name!r} on this machine's "
                              "Python path") from None
        raise PluginError(f"{where}: importing {module_name} raised "
                          f"ModuleNotFoundError: {_one_line(e)}") from None
    except Exception as e:  # noqa: BLE001 - any import-time error of user code
        raise PluginError(f"{where}: importing {module_name} raised "
                          f"{type(e).__name__}: {_one_line(e)}") from None
    for part in name.split("."):
        if not hasattr(obj, part):
            raise PluginError(f"{where}: module {module_name} has no {name!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, type) or not issubclass(obj, interface):
        what = f"class {obj.__name__}" if isinstance(obj, type) else type(obj).__name__
        raise PluginError(f"{where}: {what} does not implement "
                          f"{interface.__module__}.{interface.__name__} (subclass it)")
    missing = sorted(getattr(obj, "__abstractmethods__", ()))
    if missing:
        raise PluginError(f"{where}: {obj.__name__} does not implement "
                          f"{interface.__name__}.{', '.join(missing)}")
    return obj


def _check_value(key: str, want: Any, value: Any) -> Any:
    """value against a declared parameter type (float accepts an integer; X | None is X:
    TOML has no null)."""
    origin = typing.get_origin(want) or want
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(want) if a is not type(None)]
        return _check_value(key, args[0], value) if len(args) == 1 else value
    if want is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PluginError(f"{key}: expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise PluginError(f"{key}: must be finite, got {value}")
        return float(value)
    if want is bool or want is int or want is str:
        if not isinstance(value, want) or (want is int and isinstance(value, bool)):
            raise PluginError(f"{key}: expected {want.__name__}, got {type(value).__name__}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise PluginError(f"{key}: expected a list, got {type(value).__name__}")
        args = typing.get_args(want)
        item = args[0] if args else Any
        out = [value_ if item is Any else _check_value(f"{key}[{i}]", item, value_)
               for i, value_ in enumerate(value)]
        return tuple(out) if origin is tuple else out
    return value


def make_params(cls: type, key: str, table: Mapping[str, Any]) -> Any:
    """The instance of cls.Params (a dataclass: the plug-in's declared parameters, with
    their types and defaults) built from the config table at key; None if cls declares no
    Params and the table is empty."""
    params_cls = getattr(cls, "Params", None)
    if params_cls is None:
        if table:
            raise PluginError(f"{key}: {cls.__name__} takes no parameters, got "
                              f"{', '.join(sorted(table))}")
        return None
    if not dataclasses.is_dataclass(params_cls):
        raise PluginError(f"{key}: {cls.__name__}.Params must be a dataclass")
    hints = typing.get_type_hints(params_cls)
    fields = {f.name: f for f in dataclasses.fields(params_cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise PluginError(f"{key}.{unknown[0]}: unknown parameter of {cls.__name__} "
                          f"(it takes: {', '.join(fields) or 'none'})")
    given = {name: _check_value(f"{key}.{name}", hints.get(name, Any), v)
             for name, v in table.items()}
    missing = [n for n, f in fields.items() if n not in given
               and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise PluginError(f"{key}.{missing[0]}: {cls.__name__} needs this parameter")
    try:
        return params_cls(**given)
    except Exception as e:  # noqa: BLE001 - a __post_init__ check of user code
        raise PluginError(f"{key}: {cls.__name__}.Params refused the values: "
                          f"{type(e).__name__}: {_one_line(e)}") from None


def filter_path(where: str, value: str) -> str | None:
    """The import path a filter setting names (a built-in name or a path); None: none."""
    builtin = BUILTIN_FILTERS[where]
    return builtin[value] if value in builtin else value
