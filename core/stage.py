"""What a pipeline stage is: a ``plan`` of work items with declared inputs and
outputs, and a ``process`` that makes one item's outputs.

Stages live in the packages of their step (``processing/``, ``capture/``, ...);
``core.runner`` runs them (skipping up-to-date items, in parallel,
recording provenance).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

STAMP_DIR = ".forcekit"
"""Folder, beside an item's first output, holding the runner's stamps."""


@dataclass
class WorkItem:
    """One unit of work: its id, the files it reads and the files it writes."""

    id: str
    inputs: list[Path]
    outputs: list[Path]
    params: dict[str, Any] = field(default_factory=dict)

    def stamp_path(self, stage: str) -> Path:
        return self.outputs[0].parent / STAMP_DIR / stage / f"{self.id}.json"


class Stage(Protocol):
    """What the runner needs of a stage: a name, a version (bump it when the
    stage's outputs change for the same inputs), ``plan`` and ``process``."""

    name: str
    version: str

    def plan(self, config: Any) -> list[WorkItem]:
        """The work items with their declared inputs and outputs."""

    def process(self, item: WorkItem, config: Any) -> None:
        """Make ``item.outputs`` from ``item.inputs`` (atomic writes)."""
