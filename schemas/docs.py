"""Print the Markdown reference of every contract (``docs/schemas.md``)."""

from __future__ import annotations

from schemas import processed, submission
from schemas.json_contract import load_json_schema

JSON_SCHEMAS = ("rig", "session", "take", "manifest")


def markdown() -> str:
    parts = ["# Data contracts", "",
             "Generated from `schemas/` by `python -m schemas.docs > docs/schemas.md`; "
             "a test keeps this file current.", "",
             "Shapes use symbols bound across keys: T frames, S samples or shape "
             "coefficients, P pose values (66, 72 or 156). World frame: metres, y up, "
             "floor at y = 0. Keys under `extra/` are free for tools and ignored.", ""]
    for contract in (processed.CONTRACT, submission.CONTRACT):
        parts += [contract.describe(), ""]
    parts += ["## JSON contracts", ""]
    for name in JSON_SCHEMAS:
        doc = load_json_schema(name)
        parts += [f"### {doc['title']} (`{doc['$id']}`)", "", doc["description"], "",
                  f"Schema: `schemas/json/{name}.schema.json`; top-level fields: "
                  + ", ".join(f"`{k}`" + ("*" if k in doc.get("required", []) else "")
                              for k in doc["properties"]) + " (* required).", ""]
    return "\n".join(parts).rstrip() + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
