"""YAML files of ``configs/`` read into typed dataclasses: an unknown key or a value of the wrong type is an
:class:`~tomato_nerf.errors.InputError` naming the file and the key (``blocks[2].runs[0].budget_s``).

Only the types the benchmark configs use are understood: bool, int, float (an int is accepted), str, Path,
``Literal``, ``Optional``, ``List``, ``Dict[str, ...]``, ``Union`` of scalars and nested dataclasses.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, Dict, List, Type, TypeVar, Union

import yaml

from tomato_nerf.errors import InputError

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"

Scalar = Union[bool, int, float, str]
"""A value of a per-run override (``silhouette_loss_mult: 0.0``, ``datamanager.multiscale: false``)."""


class _Bad(ValueError):
    """A value that does not fit its field; ``where`` is the key path, filled in on the way out."""

    def __init__(self, where: str, problem: str):
        super().__init__(problem)
        self.where, self.problem = where, problem


def _name(kind: Any) -> str:
    return getattr(kind, "__name__", None) or str(kind).replace("typing.", "")


def _convert(kind: Any, value: Any, where: str) -> Any:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is Any:
        return value
    if dataclasses.is_dataclass(kind):
        return _dataclass(kind, value, where)
    if origin is typing.Literal:
        if value not in args:
            raise _Bad(where, f"{value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if origin is Union:
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:  # Optional[X]: X's own message
            return _convert(options[0], value, where)
        for option in options:
            try:
                return _convert(option, value, where)
            except _Bad:
                continue
        raise _Bad(where, f"{value!r} is not a {' or '.join(_name(a) for a in options)}")
    if origin in (list, tuple, List):
        if not isinstance(value, list):
            raise _Bad(where, f"expected a list, got {value!r}")
        item = args[0] if args else Any
        return [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, Dict):
        if not isinstance(value, dict):
            raise _Bad(where, f"expected a mapping, got {value!r}")
        return {str(k): _convert(args[1] if args else Any, v, f"{where}.{k}") for k, v in value.items()}
    if kind is bool:
        if not isinstance(value, bool):
            raise _Bad(where, f"expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _Bad(where, f"expected an integer, got {value!r}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Bad(where, f"expected a number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise _Bad(where, f"expected a string, got {value!r}")
        return value
    if kind is Path:
        if not isinstance(value, str):
            raise _Bad(where, f"expected a path, got {value!r}")
        return Path(value)
    raise TypeError(f"{where}: type {kind} is not supported by yaml_config")  # a bug in a config class, not in the file


def _dataclass(cls: Type[T], value: Any, where: str) -> T:
    if not isinstance(value, dict):
        raise _Bad(where, f"expected a mapping of {cls.__name__} fields, got {value!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(map(str, value)) - set(fields))
    if unknown:
        raise _Bad(f"{where}.{unknown[0]}" if where else unknown[0], f"unknown key (known: {', '.join(fields)})")
    missing = [name for name, f in fields.items() if name not in value
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise _Bad(where or cls.__name__, f"missing key {missing[0]!r}")
    return cls(**{k: _convert(hints[k], v, f"{where}.{k}" if where else k) for k, v in value.items()})


def from_data(cls: Type[T], data: Any, path: Path) -> T:
    """``data`` (parsed YAML) as a ``cls``; a problem raises InputError naming ``path`` and the key."""
    try:
        return _dataclass(cls, data, "")
    except _Bad as bad:
        raise InputError(f"{bad.where}: {bad.problem}", path, "fix that key or value in the file") from None


def load(cls: Type[T], path: Path) -> T:
    """The YAML file at ``path`` read into a ``cls`` (see :func:`from_data`)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as error:
        raise InputError(f"cannot read it ({error.strerror})", path) from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"not valid YAML{at}: {getattr(error, 'problem', None) or error}", path) from None
    return from_data(cls, data, path)
