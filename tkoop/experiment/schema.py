"""Typed recipe configs, checked before any work: a config (a hydra ``DictConfig`` or a plain
dict) against a dataclass schema.

Each field's annotation gives its type (``int``, ``float``, ``bool``, ``str``, ``Literal``
choices, ``X | None``, ``list[X]``, ``dict[str, X]``, a nested schema dataclass, ``Any``);
``field(metadata=...)`` gives its range (``ge``, ``gt``, ``le``, ``lt``) and ``choices``
where a literal type cannot (choices read from a registry). A schema may define
a static ``cross_check(values) -> list[str]`` for rules between fields. :func:`check_config`
collects every problem (the dotted key, the bad value and what is allowed) and raises one
:class:`~tkoop.errors.TkoopConfigError` naming them all; keys the schema does not know are
refused, never ignored.

>>> from dataclasses import dataclass, field
>>> @dataclass
... class Train:
...     epochs: int = field(default=1, metadata={"ge": 1})
...     device: Literal["cpu", "cuda"] = "cpu"
>>> try:
...     check_config({"epochs": 0, "device": "gpu", "lr": 1.0}, Train, "train")
... except TkoopConfigError as error:
...     for line in str(error).split("; "):
...         print(line)
bad config: train.lr: unknown key (known: device, epochs)
train.epochs = 0: must be >= 1
train.device = 'gpu': choose one of ['cpu', 'cuda']
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal

from tkoop.errors import TkoopConfigError

_RANGES = {"ge": (lambda v, b: v >= b, ">="), "gt": (lambda v, b: v > b, ">"),
           "le": (lambda v, b: v <= b, "<="), "lt": (lambda v, b: v < b, "<")}


def as_plain(values: Any) -> Any:
    """A hydra/OmegaConf config as plain dicts and lists (other values unchanged)."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover - omegaconf comes with hydra
        return values
    if isinstance(values, (DictConfig, ListConfig)):
        return OmegaConf.to_container(values, resolve=True)
    return values


def check_config(values: Any, schema: type, path: str = "") -> None:
    """Raises :class:`TkoopConfigError` listing every key of ``values`` that breaks
    ``schema`` (module doc); returns None when the config is sound."""
    problems = _check_schema(as_plain(values), schema, path)
    if problems:
        raise TkoopConfigError("bad config: " + "; ".join(problems))


def _name(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _check_schema(values: Any, schema: type, path: str) -> list[str]:
    if not isinstance(values, Mapping):
        return [f"{path or 'config'} = {values!r}: must be a mapping of {schema.__name__}"]
    hints = typing.get_type_hints(schema)
    fields = {f.name: f for f in dataclasses.fields(schema)}
    problems = [f"{_name(path, k)}: unknown key (known: {', '.join(sorted(fields))})"
                for k in values if k not in fields]
    for name, spec in fields.items():
        if name in values:
            problems += _check_value(values[name], hints[name], _name(path, name),
                                     spec.metadata)
    if not problems and hasattr(schema, "cross_check"):
        full = {**{k: _default(f) for k, f in fields.items()}, **values}
        problems += [_under(path, p, fields) for p in schema.cross_check(full)]
    return problems


def _under(path: str, problem: str, fields: Mapping) -> str:
    """A cross check's problem under the schema's ``path``: ``train.device = ...`` where it
    begins with one of the schema's keys, ``control: ...`` otherwise."""
    if not path:
        return problem
    head = re.split(r"[ .\[=]", problem, maxsplit=1)[0]
    return f"{path}.{problem}" if head in fields else f"{path}: {problem}"


def _default(spec: dataclasses.Field) -> Any:
    if spec.default is not dataclasses.MISSING:
        return spec.default
    if spec.default_factory is not dataclasses.MISSING:
        return spec.default_factory()
    return None


def _check_value(value: Any, kind: Any, key: str, metadata: Mapping = types.MappingProxyType({})
                 ) -> list[str]:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is Any:
        return []
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return []
        options = [a for a in args if a is not type(None)]
        found = [_check_value(value, a, key, metadata) for a in options]
        if any(not f for f in found):
            return []
        # the one option of the value's own kind: its problem (``0`` for ``int | list[int]``
        # with ``ge: 1`` is out of range, not of the wrong type)
        fitting = [f for a, f in zip(options, found) if _of_kind(value, a)]
        if len(fitting) == 1:
            return fitting[0]
        return found[0] if len(found) == 1 else [
            f"{key} = {value!r}: must be {' or '.join(_describe(a) for a in args)}"]
    if origin is Literal:
        return [] if value in args else [f"{key} = {value!r}: choose one of {list(args)}"]
    if dataclasses.is_dataclass(kind):
        return _check_schema(value, kind, key)
    if origin is list:
        if not isinstance(value, (list, tuple)):
            return [f"{key} = {value!r}: must be a list of {_describe(args[0])}"]
        problems = [p for i, v in enumerate(value)
                    for p in _check_value(v, args[0], f"{key}[{i}]", metadata)]
        if not problems and "min_length" in metadata and len(value) < metadata["min_length"]:
            problems.append(f"{key} = {value!r}: needs at least {metadata['min_length']} "
                            f"entries")
        return problems
    if origin is dict:
        if not isinstance(value, Mapping):
            return [f"{key} = {value!r}: must be a mapping"]
        return [p for k, v in value.items() for p in _check_value(v, args[1], f"{key}.{k}",
                                                                  metadata)]
    return _check_scalar(value, kind, key, metadata)


def _of_kind(value: Any, kind: Any) -> bool:
    """Whether ``value`` is of ``kind``'s sort (a mapping, a list, a number, a string, ...),
    whatever its range or choices."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is Any:
        return True
    if origin is Literal:
        return any(type(value) is type(a) for a in args)
    if dataclasses.is_dataclass(kind) or origin is dict:
        return isinstance(value, Mapping)
    if origin is list:
        return isinstance(value, (list, tuple))
    if origin in (typing.Union, types.UnionType):
        return any(_of_kind(value, a) for a in args)
    if kind is type(None):
        return value is None
    return not _check_scalar(value, kind, "", {}) or (
        kind is float and isinstance(value, (int, float)) and not isinstance(value, bool))


def _check_scalar(value: Any, kind: Any, key: str, metadata: Mapping) -> list[str]:
    ok = {bool: isinstance(value, bool),
          int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, (int, float)) and not isinstance(value, bool),
          str: isinstance(value, str)}.get(kind)
    if ok is None:
        raise TypeError(f"schema type {kind!r} of {key} is not supported")
    if not ok:
        return [f"{key} = {value!r}: must be {_describe(kind)}"]
    if value != value:  # NaN
        return [f"{key} = {value!r}: must be a number, not NaN"]
    if "choices" in metadata and value not in metadata["choices"]:
        return [f"{key} = {value!r}: choose one of {sorted(metadata['choices'])}"]
    for bound, (holds, symbol) in _RANGES.items():
        if bound in metadata and not holds(value, metadata[bound]):
            return [f"{key} = {value!r}: must be {symbol} {metadata[bound]}"]
    return []


def _describe(kind: Any) -> str:
    if kind is type(None):
        return "null"
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is Literal:
        return f"one of {list(args)}"
    if origin is list:
        return f"a list of {_describe(args[0])}"
    return {bool: "true or false", int: "an integer", float: "a number",
            str: "a string"}.get(kind, getattr(kind, "__name__", str(kind)))
