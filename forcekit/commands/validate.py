"""``forcekit validate PATH``: check any file or folder against its contract."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import schemas
from core.config import option
from forcekit.cli import Command


@dataclass
class ValidateConfig:
    """Configuration of ``forcekit validate``."""

    path: Path = option(help="a processed or submission .npz, a rig / take / manifest .json, "
                        "or a raw session folder", positional=True)
    kind: Literal["auto", *schemas.KINDS] = option("auto", "contract to check against "
                                                   "(auto: detect)")
    verify_files: bool = option(False, "for a manifest: also check every file's size and hash")
    json: bool = option(False, "print the result as JSON")


def run_validate(cfg: ValidateConfig) -> int:
    kind, errors = schemas.validate_path(cfg.path, None if cfg.kind == "auto" else cfg.kind,
                                         verify_files=cfg.verify_files)
    if cfg.json:
        print(json.dumps({"path": str(cfg.path), "kind": kind, "valid": not errors,
                          "errors": [{"file": e.file, "key": e.key, "frame": e.frame,
                                      "expected": e.expected, "actual": e.actual}
                                     for e in errors]}, indent=2))
    elif errors:
        for e in errors:
            print(f"invalid: {e.message()}")
        if kind == "unknown":
            print(f"{cfg.path}: not a kind forcekit knows ({', '.join(schemas.KINDS)})")
        else:
            print(f"{cfg.path}: {len(errors)} problem(s) as {'an' if kind[0] in 'aeiou' else 'a'}"
                  f" {kind}")
    else:
        print(f"{cfg.path}: valid {kind}")
    return 1 if errors else 0


COMMANDS = [Command(("validate",), ValidateConfig, run_validate,
                    "check a file or folder against its schema; exit 1 if it does not match")]
