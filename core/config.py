"""Documented configuration fields, shared by every stage's config dataclass.

A stage's configuration is a dataclass whose fields are made with
:func:`option`, which stores the field's documentation; ``forcekit``
generates the command line from these dataclasses. No configuration is
read from the environment or from files at import time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_MISSING = dataclasses.MISSING


def option(default: Any = _MISSING, help: str = "", *, positional: bool = False,
           flag: str | None = None, default_factory: Any = _MISSING,
           affects_output: bool = True, aliases: tuple[str, ...] = (),
           flatten: bool = False) -> Any:
    """A documented dataclass field.

    default : omitted -> the argument is required
    help : the field's documentation (shown by ``--help``)
    positional : a positional command-line argument
    flag : the option's name if not ``--field-name``
    affects_output : ``False`` for fields such as ``workers`` that never
        change what a stage writes (left out of up-to-date checks)
    aliases : further option names (e.g. ``("--force",)``)
    flatten : a nested config whose options keep their own names (``--workers``, not
        ``--run-workers``)
    """
    meta = {"help": help, "positional": positional, "flag": flag,
            "affects_output": affects_output, "aliases": aliases, "flatten": flatten}
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass
class RunOptions:
    """How a stage runs, never what it writes: shared by every stage's config (its field
    ``run``) and read by :func:`core.runner.run_stage`."""

    workers: int = option(1, "parallel worker processes (one work item each; 0: one per CPU)",
                          affects_output=False)
    executor: str = option("local", "where items run: 'local' (a process pool of "
                           "--workers) or 'ray' (one task per item on a local Ray instance, "
                           "or on the cluster at $RAY_ADDRESS)", affects_output=False)
    rerun: bool = option(False, "recompute items even when their outputs are up to date",
                         affects_output=False, aliases=("--force",))
    progress: bool = option(True, "show progress bars", affects_output=False)


def run_options(**defaults: Any) -> Any:
    """The ``run`` field of a stage's config (its options are ``--workers``,
    ``--executor``, ``--rerun`` / ``--force`` and ``--progress``); ``defaults`` change
    the stage's own defaults (e.g. ``progress=False``)."""
    return option(default_factory=lambda: RunOptions(**defaults), help="how the stage runs "
                  "(never what it writes)", affects_output=False, flatten=True)


def to_dict(config: Any, only_output_fields: bool = False,
            absolute_paths: bool = False) -> dict[str, Any]:
    """A JSON-ready dict of a config dataclass (paths as strings, made absolute against
    the working folder where ``absolute_paths``)."""
    out = {}
    for f in dataclasses.fields(config):
        if only_output_fields and not f.metadata.get("affects_output", True):
            continue
        v = getattr(config, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v, only_output_fields, absolute_paths)
        if isinstance(v, Path):
            v = str(v.absolute() if absolute_paths else v)
        out[f.name] = v
    return out
