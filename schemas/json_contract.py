"""Contracts for JSON files: a JSON Schema (shipped in ``schemas/json/``) plus
checks JSON Schema cannot express (rotations, cross references).

Errors name the file, the field path (``cameras[1].color.fx``), what the
schema asks for and what was found.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from core.errors import SchemaError

JSON_DIR = "json"


@functools.cache
def load_json_schema(name: str) -> dict[str, Any]:
    """The JSON Schema document ``schemas/json/<name>.schema.json``."""
    text = resources.files("schemas").joinpath(JSON_DIR, f"{name}.schema.json").read_text()
    return json.loads(text)


def field_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(root)"


def _short(value: Any, limit: int = 80) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= limit else text[: limit - 3] + "..."


SemanticCheck = Callable[[dict[str, Any], str, Path | None], list[SchemaError]]


@dataclass
class JsonContract:
    """A versioned JSON document type."""

    name: str
    version: str
    schema_name: str
    checks: list[SemanticCheck] = field(default_factory=list)

    @functools.cached_property
    def schema(self) -> dict[str, Any]:
        return load_json_schema(self.schema_name)

    def validate(self, doc: Any, file: str | None = None, base: Path | None = None
                 ) -> list[SchemaError]:
        """All violations in ``doc``; ``base`` is the folder relative paths refer to."""
        from jsonschema import Draft202012Validator

        validator = Draft202012Validator(self.schema)
        errors = []
        for err in sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path)):
            expected = f"{err.validator} {_short(err.validator_value)}"
            if err.validator == "required":
                missing = err.message.split("'")[1] if "'" in err.message else err.message
                errors.append(SchemaError(file, field_path([*err.absolute_path, missing]),
                                          "a required field", "it is missing"))
                continue
            if err.validator == "additionalProperties":
                expected = "only the fields the schema defines"
            errors.append(SchemaError(file, field_path(err.absolute_path), expected,
                                      _short(err.instance)))
        if not errors:
            for check in self.checks:
                errors += check(doc, file, base)
        return errors

    def load(self, path: str | Path, base: Path | None = None) -> tuple[Any, list[SchemaError]]:
        """Read and validate a JSON file: (document, violations)."""
        path = Path(path)
        doc, errors = read_json(path)
        if errors:
            return None, errors
        return doc, self.validate(doc, str(path), base or path.parent)

    def validate_file(self, path: str | Path) -> list[SchemaError]:
        return self.load(path)[1]


def read_json(path: Path) -> tuple[Any, list[SchemaError]]:
    """Parse a JSON file; problems become :class:`SchemaError` s."""
    try:
        return json.loads(path.read_text(encoding="utf-8")), []
    except FileNotFoundError:
        return None, [SchemaError(path, None, "an existing JSON file", "no such file")]
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return None, [SchemaError(path, None, "valid UTF-8 JSON", f"a parse error ({exc})")]
