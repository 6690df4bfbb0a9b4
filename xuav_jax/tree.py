"""The config tree's machinery: nested frozen dataclasses, one documented field each.

A config node is a frozen dataclass whose fields are leaves (numbers, strings, flags, tuples
of ints, ``None``-able ints) or further nodes.  Each field is documented once, by the string
literal under it (an attribute docstring, as in :class:`xuav_jax.sim.env.EnvConfig`); that text
is what every ``--help`` prints.  A node may define ``check(self) -> list[(bool, str)]``: its
range checks, run by :func:`validate` (with every float leaf also checked for NaN and, unless
its default is infinite, for infinity).  Paths are dotted: ``env.reward.alpha1``.

Overrides name a leaf by its path, the one route everywhere: in code :func:`replace`
(``replace(env_config, "reward.alpha1", 40)``); on command lines ``PATH=VALUE`` strings
(``--set env.reward.alpha1=40``, Playground style, applied by :func:`apply`) and the flags
``--env.reward.alpha1 40`` (with ``--alpha1 40`` where the last name is unique,
:func:`short_names`; :func:`xuav_jax.cli.add_config_arguments`), parsed by the leaf's
annotated type.  Every failure is a :class:`ConfigError` with a one-line message.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import math
import textwrap
import types
import typing
from typing import Any, NamedTuple

from xuav_jax.errors import UserError


class ConfigError(UserError):
    """A config value or override that cannot make a run (one-line message)."""


class Leaf(NamedTuple):
    """One leaf field of a config tree."""

    path: str  # dotted path from the root, e.g. "env.reward.alpha1"
    type: Any  # its annotated type
    value: Any  # its value in the tree it was read from
    doc: str  # its attribute docstring


@functools.lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """``{field name: docstring}`` of a dataclass, from the string literal under each field."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    body = ast.parse(source).body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def is_node(value) -> bool:
    """Whether ``value`` is a config node (a dataclass instance), not a leaf."""
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def leaves(config, prefix: str = "") -> list[Leaf]:
    """Every leaf of ``config``, depth first in field order."""
    out = []
    hints = _hints(type(config))
    docs = field_docs(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        path = f"{prefix}{f.name}"
        if is_node(value):
            out += leaves(value, path + ".")
        else:
            out.append(Leaf(path, hints[f.name], value, docs.get(f.name, "")))
    return out


def nodes(config, prefix: str = "") -> list[tuple[str, Any]]:
    """``(path, node)`` of ``config`` and every node under it (the root's path is ``""``)."""
    out = [(prefix.rstrip("."), config)]
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if is_node(value):
            out += nodes(value, f"{prefix}{f.name}.")
    return out


def get(config, path: str):
    """The value at dotted ``path``."""
    for name in path.split("."):
        if not is_node(config) or name not in {f.name for f in dataclasses.fields(config)}:
            raise ConfigError(f"unknown config field {path!r}")
        config = getattr(config, name)
    return config


_MISSING = object()


def replace(config, path, value=_MISSING):
    """``config`` with the value at dotted ``path`` replaced (nodes along the way copied):
    ``replace(env_config, "reward.alpha1", 50)``; or with every ``{path: value}`` of a mapping
    replaced in order: ``replace(config, {"train.num_envs": 64, "sac.batch_size": 512})``."""
    if value is _MISSING:
        if not isinstance(path, dict):
            raise TypeError("replace(config, path, value) or replace(config, {path: value, ...})")
        for p, v in path.items():
            config = replace(config, p, v)
        return config
    head, _, rest = path.partition(".")
    if not is_node(config) or head not in {f.name for f in dataclasses.fields(config)}:
        raise ConfigError(f"unknown config field {path!r}")
    if rest:
        return dataclasses.replace(config, **{head: replace(getattr(config, head), rest, value)})
    if is_node(getattr(config, head)) and not is_node(value):
        raise ConfigError(f"{path!r} is a group of settings, not one; set one of its fields")
    return dataclasses.replace(config, **{head: value})


def _optional(kind) -> tuple[bool, Any]:
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return True, rest[0]
    return False, kind


def parse_value(kind, text: str, path: str = "value"):
    """``text`` as a value of the annotated type ``kind`` (int, float, bool, str, tuple[int, ...],
    optionally ``| None``); ``ConfigError`` naming ``path`` otherwise."""
    optional, kind = _optional(kind)
    text = text.strip()
    if optional and text.lower() in ("none", "null", ""):
        return None
    try:
        if kind is bool:
            low = text.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if kind is str:
            return text
        if typing.get_origin(kind) is tuple:
            item = typing.get_args(kind)[0]
            return tuple(parse_value(item, t, path) for t in text.replace(",", " ").split())
    except (ValueError, ConfigError):
        pass
    else:
        raise ConfigError(f"{path}: unsupported field type {kind}")
    name = getattr(kind, "__name__", str(kind))
    raise ConfigError(f"{path} must be {'an' if name[0] in 'aeiou' else 'a'} {name}, got {text!r}")


def override(config, assignment: str, allowed: tuple[str, ...] = ()):
    """``config`` with one ``PATH=VALUE`` assignment applied (``allowed``: path prefixes it may
    touch, e.g. ``("env.",)``; empty = any)."""
    path, sep, text = assignment.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ConfigError(f"expected PATH=VALUE (e.g. env.reward.alpha1=40), got {assignment!r}")
    if allowed and not any(path.startswith(a) for a in allowed):
        raise ConfigError(f"{path!r} cannot be set here (only {', '.join(a + '*' for a in allowed)})")
    by_path = {leaf.path: leaf for leaf in leaves(config)}
    if path not in by_path:
        near = [p for p in by_path if p.endswith("." + path.split(".")[-1]) or p == path.split(".")[-1]]
        hint = f"; did you mean {near[0]}?" if near else ""
        raise ConfigError(f"unknown config field {path!r}{hint}")
    return replace(config, path, parse_value(by_path[path].type, text, path))


def apply(config, assignments, allowed: tuple[str, ...] = ()):
    """``config`` with every ``PATH=VALUE`` of ``assignments`` applied in order."""
    for a in assignments:
        config = override(config, a, allowed)
    return config


def validate(config) -> None:
    """``ConfigError`` naming the first value that cannot make a run.

    Float leaves must not be NaN, nor infinite unless their default is; then each node's
    ``check()`` (a list of ``(ok, message)``) runs.
    """
    for leaf in leaves(config):
        if isinstance(leaf.value, float):
            default = _default(config, leaf.path)
            if math.isnan(leaf.value) or (math.isinf(leaf.value) and not (isinstance(default, float) and math.isinf(default))):
                raise ConfigError(f"{leaf.path} must be a finite number, got {leaf.value}")
    for path, node in nodes(config):
        check = getattr(node, "check", None)
        for ok, message in (check() if check else ()):
            if not ok:
                raise ConfigError(f"{path + '.' if path else ''}{message}")


def _default(config, path: str):
    *parents, name = path.split(".")
    node = config
    for p in parents:
        node = getattr(node, p)
    f = {f.name: f for f in dataclasses.fields(node)}[name]
    return f.default if f.default is not dataclasses.MISSING else None


def to_dict(config) -> dict:
    """JSON-ready nested dict (tuples become lists)."""
    return dataclasses.asdict(config)


def from_dict(cls: type, data: dict):
    """Inverse of :func:`to_dict` for node class ``cls``; ``ConfigError`` on unknown fields.
    Missing fields keep their defaults."""
    if not isinstance(data, dict):
        raise ConfigError(f"expected a mapping for {cls.__name__}, got {type(data).__name__}")
    hints = _hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(known)
    if unknown:
        raise ConfigError(f"unknown config field(s) of {cls.__name__}: {', '.join(sorted(unknown))}")
    kwargs = {}
    for name, value in data.items():
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            kwargs[name] = from_dict(kind, value)
        elif typing.get_origin(_optional(kind)[1]) is tuple and value is not None:
            kwargs[name] = tuple(value)
        elif _optional(kind)[1] is float and isinstance(value, int) and not isinstance(value, bool):
            kwargs[name] = float(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def short_names(config) -> dict[str, str]:
    """``{path: last name}`` of the leaves whose last name no other leaf of ``config`` has: the
    short aliases a command line may offer (``alpha1`` for ``env.reward.alpha1``)."""
    paths = [leaf.path for leaf in leaves(config)]
    last = [p.rsplit(".", 1)[-1] for p in paths]
    return {p: n for p, n in zip(paths, last) if last.count(n) == 1}
