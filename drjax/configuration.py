"""Config files and command-line overrides: `--config FILE` plus `--config.a.b=value`.

A config file is a Python file with `get_config() -> ml_collections.ConfigDict`; variants import
their siblings by bare name (`import default`), so the file's folder is put on sys.path while it
loads. `FILE.py:ARG` calls `get_config(ARG)` instead, as ml_collections' config_flags does (a
multi-stage recipe picks a row of its table: `configs/backbone_synthetic.py:stage=20`).
Overrides may only set keys that exist: a typo is a ConfigError, not a silent new key.
"""

from __future__ import annotations

import ast
import contextlib
import difflib
import importlib.util
import json
import pathlib
import sys

import ml_collections

from drjax.errors import ConfigError

OVERRIDE_PREFIX = "--config."
# What drjax.train can train (drjax.tasks has one module per name); a config without
# config.task predates the key and trains the refiner.
TASKS = ("refiner", "backbone")
DEFAULT_TASK = "refiner"


@contextlib.contextmanager
def _on_sys_path(folder: pathlib.Path):
    sys.path.insert(0, str(folder))
    before = set(sys.modules)
    try:
        yield
    finally:
        sys.path.remove(str(folder))
        # Sibling configs ("default") must not leak between two config folders.
        for name in set(sys.modules) - before:
            module_file = getattr(sys.modules[name], "__file__", None) or ""
            if pathlib.Path(module_file).parent == folder:
                del sys.modules[name]


def split_config_arg(spec) -> tuple[pathlib.Path, str | None]:
    """("FILE.py", "ARG") for "FILE.py:ARG", (spec, None) for a path without an argument."""
    text = str(spec)
    if pathlib.Path(text).is_file() or ".py:" not in text:
        return pathlib.Path(text), None
    head, _, arg = text.partition(".py:")
    return pathlib.Path(head + ".py"), arg


def load_config(path, overrides=()) -> ml_collections.ConfigDict:
    """Loads `get_config()` (`get_config(ARG)` for "FILE.py:ARG") from the Python file at `path`
    and applies `overrides`."""
    path, arg = split_config_arg(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    folder = path.resolve().parent
    spec = importlib.util.spec_from_file_location(f"_drjax_config_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    with _on_sys_path(folder):
        try:
            spec.loader.exec_module(module)
        except Exception as err:
            raise ConfigError(f"{path}: cannot load config: {type(err).__name__}: {err}") from err
    if not hasattr(module, "get_config"):
        raise ConfigError(f"{path}: a config file must define get_config()")
    if arg is None:
        config = module.get_config()
    else:
        try:
            config = module.get_config(arg)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{path}: get_config({arg!r}): {err}") from err
    apply_overrides(config, overrides)
    return config


def _all_keys(config, prefix="") -> list[str]:
    keys = []
    for key, value in config.items():
        keys.append(prefix + key)
        if isinstance(value, ml_collections.ConfigDict):
            keys.extend(_all_keys(value, f"{prefix}{key}."))
    return keys


def _parse_value(key: str, text: str, current, field_type):
    if field_type is bool or isinstance(current, bool):
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise ConfigError(f"--config.{key}: expected true or false, got {text!r}")
    if text in ("None", "none", "null") and current is None:
        return None
    if field_type is str or isinstance(current, str):
        return text
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError) as err:
        if isinstance(current, tuple):  # --config.model.extra_inputs=backbone_valid,disparity
            return tuple(part.strip() for part in text.split(",") if part.strip())
        raise ConfigError(f"--config.{key}: cannot parse {text!r} as a Python literal") from err
    if value is None:
        return None
    if isinstance(current, tuple) and isinstance(value, list):
        value = tuple(value)
    if isinstance(current, tuple) and isinstance(value, str):
        value = (value,)
    expected = field_type or (type(current) if current is not None else None)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if expected is not None and not isinstance(value, expected):
        raise ConfigError(
            f"--config.{key}={text}: expected {expected.__name__}, got {type(value).__name__}"
        )
    return value


def apply_overrides(config: ml_collections.ConfigDict, overrides) -> None:
    """Sets each "a.b=value" (or "--config.a.b=value") in `config`, in place."""
    known = _all_keys(config)
    for item in overrides:
        text = item[len(OVERRIDE_PREFIX):] if item.startswith(OVERRIDE_PREFIX) else item
        if "=" not in text:
            raise ConfigError(f"config override {item!r} must look like --config.a.b=value")
        key, raw = text.split("=", 1)
        node = config
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.get(part) if isinstance(node, ml_collections.ConfigDict) else None
            if not isinstance(child, ml_collections.ConfigDict):
                node = None
                break
            node = child
        if node is None or parts[-1] not in node:
            close = difflib.get_close_matches(key, known, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ConfigError(f"unknown config key {key!r}{hint}")
        leaf = parts[-1]
        if isinstance(node[leaf], ml_collections.ConfigDict):
            raise ConfigError(f"config key {key!r} is a section; set one of its keys")
        field_type = node.get_type(leaf) if hasattr(node, "get_type") else None
        node[leaf] = _parse_value(key, raw, node[leaf], field_type)


def split_overrides(argv) -> tuple[list[str], list[str]]:
    """Separates "--config.a.b=v" (also "--config.a.b v") from the other arguments."""
    overrides, rest = [], []
    argv = list(argv)
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg.startswith(OVERRIDE_PREFIX):
            if "=" not in arg and i + 1 < len(argv):
                arg = f"{arg}={argv[i + 1]}"
                i += 1
            overrides.append(arg)
        else:
            rest.append(arg)
        i += 1
    return overrides, rest


def to_json(config: ml_collections.ConfigDict) -> str:
    """The resolved config as JSON (tuples become lists)."""
    return json.dumps(config.to_dict(), indent=2, sort_keys=True)


def from_json(text: str) -> ml_collections.ConfigDict:
    return ml_collections.ConfigDict(json.loads(text))


def task_name(config) -> str:
    """config.task, "refiner" when the config predates the key; ConfigError if unknown."""
    name = config.get("task", DEFAULT_TASK) if hasattr(config, "get") else DEFAULT_TASK
    name = name or DEFAULT_TASK
    if name not in TASKS:
        raise ConfigError(f"config.task must be one of {TASKS}, got {name!r}")
    return name
