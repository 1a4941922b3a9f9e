"""The command line, generated from the stages' configuration dataclasses.

Each field carries its documentation in ``metadata["help"]`` (made with
:func:`core.config.option`), and its type decides the argument: ``bool`` becomes
``--x/--no-x``, ``Literal[...]`` a choice, ``Path``/``int``/``float``/``str``
a typed value, ``list[T]`` several values. A field made with
``positional=True`` is a positional argument. Nothing is read from the
environment or from files at import time.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from core.config import option, to_dict  # noqa: F401  (re-exported)

_MISSING = dataclasses.MISSING


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def add_arguments(parser: argparse.ArgumentParser, cls: type, prefix: str = "",
                  defaults: Any = None, flag_prefix: str | None = None) -> None:
    """Add one argument per field of the dataclass ``cls`` to ``parser``.

    A field whose type is itself a dataclass adds that dataclass's fields as
    ``--<field>-<subfield>`` options (in an argument group of their own; a field made
    with ``flatten=True``, such as every stage's ``run``, keeps ``--<subfield>``),
    defaulting to the values of the parent field's default (``defaults``: e.g. a
    ``default_factory`` that sets a nested config's fields), else the nested class's.
    """
    flag_prefix = prefix if flag_prefix is None else flag_prefix
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            group = parser.add_argument_group(f.name, f.metadata.get("help") or tp.__doc__)
            nested = getattr(defaults, f.name) if defaults is not None else (
                f.default_factory() if f.default_factory is not _MISSING else None)
            flat = f.metadata.get("flatten", False)
            add_arguments(group, tp, prefix=f"{prefix}{f.name}.", defaults=nested,
                          flag_prefix=flag_prefix if flat else f"{flag_prefix}{f.name}.")
            continue
        meta = f.metadata
        help_text = meta.get("help", "")
        has_default = f.default is not _MISSING or f.default_factory is not _MISSING
        default = f.default if f.default is not _MISSING else (
            f.default_factory() if f.default_factory is not _MISSING else None)
        if defaults is not None:
            default = getattr(defaults, f.name)
        text = help_text + (f" (default: {default})" if has_default and default not in
                            (None, "", []) else "")
        kwargs: dict[str, Any] = {"help": text.replace("%", "%%")}  # argparse %-formats
        if get_origin(tp) is Literal:
            kwargs["choices"] = list(get_args(tp))
            kwargs["type"] = type(get_args(tp)[0])
        elif get_origin(tp) is list:
            kwargs["nargs"] = "+"
            kwargs["type"] = get_args(tp)[0]
        elif tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif tp in (int, float, str, Path):
            kwargs["type"] = tp
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported option type {tp}")
        if meta.get("positional"):
            if has_default:
                kwargs["nargs"] = "?"
                kwargs["default"] = default
            parser.add_argument(prefix + f.name, metavar=f.name.upper(), **kwargs)
            continue
        flag = meta.get("flag") or "--" + (flag_prefix + f.name).replace(".", "-").replace(
            "_", "-")
        if has_default:
            kwargs["default"] = default
        else:
            kwargs["required"] = True
        if tp is not bool and "choices" not in kwargs:
            kwargs["metavar"] = f.name.upper()
        parser.add_argument(flag, *meta.get("aliases", ()), dest=prefix + f.name, **kwargs)


def from_namespace(cls: type, ns: argparse.Namespace, prefix: str = "") -> Any:
    """Build the dataclass ``cls`` (and nested config dataclasses) from parsed arguments."""
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            values[f.name] = from_namespace(tp, ns, prefix=f"{prefix}{f.name}.")
        else:
            values[f.name] = getattr(ns, prefix + f.name)
    return cls(**values)
