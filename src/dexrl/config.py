"""One config mechanism: nested frozen dataclasses, one resolver for ``--set key=value``.

Every system's settings are frozen dataclasses with a doc string per field, nested (a task
config holds its scene config; a run config holds the task and the learner config). A user
changes them with ``--set key=value``:

- ``key`` is a dotted path through the nesting (``task.scene.control_hz``), or any unique
  suffix of one (``control_hz``, ``scene.control_hz``); an ambiguous or unknown key is refused,
  listing the valid keys.
- ``value`` is parsed by the field's type hint: bool (true/false/1/0/yes/no), int, float, str,
  ``X | None`` (``none``), tuples (``0.1,0.2`` or ``(0.1, 0.2)``) and ``dict[str, float]``
  fields by key (``task.weights.rotation=10``).

:func:`to_dict` / :func:`from_dict` round-trip a config through JSON, so that ``run.json``
stores the resolved config, never raw strings. Why not ``tyro``: the CLI verbs take a task
name first and build the config class from the registry, and suffix keys keep the command
lines of the papers' presets short; this resolver is 100 lines and has no dependency.
"""

from __future__ import annotations

import ast
import dataclasses
import types
import typing
from typing import Any


class ConfigError(ValueError):
    """A ``--set`` item or a stored config that does not fit the config class."""


def _hints(cls) -> dict[str, Any]:
    import sys

    mod = sys.modules.get(cls.__module__)
    return typing.get_type_hints(cls, globalns=vars(mod) if mod else None)


def leaf_paths(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """``{"scene.control_hz": hint, "weights.rotation": float, ...}`` of a config instance."""
    out: dict[str, Any] = {}
    hints = _hints(type(cfg))
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        path = prefix + f.name
        if dataclasses.is_dataclass(v):
            out.update(leaf_paths(v, path + "."))
        elif isinstance(v, dict) and typing.get_origin(hints[f.name]) is dict:
            val_hint = typing.get_args(hints[f.name])[1]
            out[path] = hints[f.name]
            for k in v:
                out[f"{path}.{k}"] = val_hint
        else:
            out[path] = hints[f.name]
    return out


def parse_value(text: str, hint: Any) -> Any:
    """``text`` → a value of type ``hint`` (see the module doc string)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and text.strip().lower() in ("none", "null", ""):
            return None
        return parse_value(text, next(a for a in args if a is not type(None)))
    if origin is typing.Literal:
        if text not in args:
            raise ValueError(f"expected one of {list(args)}, got {text!r}")
        return text
    if hint is bool:
        t = text.strip().lower()
        if t in ("1", "true", "yes", "on"):
            return True
        if t in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected true/false, got {text!r}")
    if hint in (int, float, str):
        return hint(text)
    if origin is tuple:
        t = text.strip()
        if t.startswith(("(", "[")):
            items = ast.literal_eval(t)
            items = items if isinstance(items, (list, tuple)) else (items,)
        else:
            items = [x.strip() for x in t.split(",") if x.strip()]
        elem = args[0] if args else str
        return tuple(parse_value(str(x), elem) for x in items)
    raise ValueError(f"cannot parse {text!r} as {hint}")


def resolve_key(cfg: Any, key: str) -> str:
    """A full dotted path for ``key`` (a path or a unique suffix of one)."""
    paths = leaf_paths(cfg)
    if key in paths:
        return key
    hits = [p for p in paths if p.endswith("." + key)]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise ConfigError(f"--set key {key!r} is ambiguous: {', '.join(hits)}")
    raise ConfigError(f"unknown --set key {key!r}; valid keys: {', '.join(paths)}")


def apply_sets(cfg: Any, sets: list[str] | tuple[str, ...]) -> Any:
    """A new config with every ``key=value`` of ``sets`` applied (errors name the item).

    All of them are applied together and each config checked once, with all its changes:
    settings that depend on each other (``depth_fit`` needs ``obs=depth-points``) may come
    in any order. A key given twice keeps its last value."""
    changes: dict[tuple[str, ...], Any] = {}
    items: list[str] = []
    for item in sets:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, text = (s.strip() for s in item.split("=", 1))
        path = resolve_key(cfg, key)
        hint = leaf_paths(cfg)[path]
        try:
            value = parse_value(text, hint)
        except (ValueError, SyntaxError, TypeError) as e:
            raise ConfigError(f"bad value for {path}: {text!r} ({e}); expected {hint}") from e
        changes[tuple(path.split("."))] = value
        items.append(f"{path}={text}")
    if not changes:
        return cfg
    try:
        return _replace_all(cfg, changes)
    except (ValueError, TypeError) as e:  # the dataclasses' own checks
        what = "--set " + " --set ".join(items)
        raise ConfigError(f"bad {what}: {e}") from e


def _replace_all(cfg: Any, changes: dict[tuple[str, ...], Any]) -> Any:
    """``cfg`` with every (path → value) of ``changes``, each dataclass rebuilt once."""
    direct: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for parts, value in changes.items():
        if len(parts) == 1:
            direct[parts[0]] = value
        else:
            nested.setdefault(parts[0], {})[parts[1:]] = value
    for head, sub in nested.items():
        cur = getattr(cfg, head)
        if isinstance(cur, dict):
            direct[head] = {**cur, **{p[0]: v for p, v in sub.items()}}
        else:
            direct[head] = _replace_all(cur, sub)
    return dataclasses.replace(cfg, **direct)


def override(cfg: Any, **values: Any) -> Any:
    """Keyword overrides by path or unique suffix (``override(cfg, control_hz=20)``), applied
    together as :func:`apply_sets` applies its items."""
    changes = {tuple(resolve_key(cfg, k.replace("__", ".")).split(".")): v
               for k, v in values.items()}  # fmt: skip
    return _replace_all(cfg, changes) if changes else cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict of a config (tuples become lists)."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Inverse of :func:`to_dict`; unknown keys are refused (a config of another version)."""
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{cls.__name__} has no field(s) {unknown}")
    kw = {}
    for name, v in data.items():
        kw[name] = _coerce(v, hints[name])
    return cls(**kw)


def _coerce(v: Any, hint: Any) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if v is None:
            return None
        return _coerce(v, next(a for a in args if a is not type(None)))
    if dataclasses.is_dataclass(hint) and isinstance(v, dict):
        return from_dict(hint, v)
    if origin is tuple and isinstance(v, (list, tuple)):
        elem = args[0] if args else None
        return tuple(_coerce(x, elem) if elem else x for x in v)
    if origin is dict and isinstance(v, dict):
        return dict(v)
    return v
