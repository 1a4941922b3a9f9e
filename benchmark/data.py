"""The benchmark's view of a processed dataset: a split's sequences, their
objects (mesh and distance field) and the body model that made them.

Reads the processed dataset folder (``splits.json``, ``sequences/``,
``objects/``) through the data contracts only.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz
from core.body import BodyModel
from core.body.loaders import load_body_model_by_id
from core.errors import ConfigError, SchemaError
from core.hashing import sha256_file
from core.mesh import ObjectMesh
from core.rotations import axis_angle_to_matrix
from core.sdf import DistanceField, build_distance_field
from core.stage import STAMP_DIR
from schemas.processed import ProcessedSequence

ACTIONS = ("carry", "push", "pull")
FIELD_VERSION = 1
"""Bump when core.sdf's construction changes (invalidates cached fields)."""


class TestSequence(ProcessedSequence):
    """One ground-truth sequence of a split, with what the benchmark derives from it."""

    @property
    def action(self) -> str:
        """The dominant interaction channel (carry / push / pull)."""
        a = self.data["actions"][:, 2:].sum(axis=0)
        if a.max() < 1e-6:  # never moved (failed): carry if the force lifts, else push
            return "carry" if np.abs(self.data["human_force"][:, 1]).max() > 0 else "push"
        return ACTIONS[int(np.argmax(a))]

    @property
    def active(self) -> np.ndarray:
        """(T,) bool interaction frames (interaction channels > 0.5, else contact frames)."""
        act = self.data["actions"][:, 2:].sum(axis=1) > 0.5
        return act if act.any() else self.data["contacts"].any(axis=1)

    @functools.cached_property
    def obj_rot_matrices(self) -> np.ndarray:
        """(T, 3, 3) object-to-world rotations, computed once per sequence (read-only)."""
        m = axis_angle_to_matrix(np.asarray(self.data["obj_rot"], dtype=np.float64))
        m.setflags(write=False)
        return m


class Dataset:
    """A processed dataset folder as the benchmark reads it."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not (self.root / "sequences").is_dir() and not (self.root / "inputs").is_dir():
            raise ConfigError(f"{self.root}: not a processed dataset folder (no sequences/, "
                              "and no inputs/ of a downloaded inputs package)")

    def split(self, name: str) -> list[str]:
        path = self.root / "splits.json"
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError as exc:
            raise ConfigError(f"{path}: no splits (run forcekit splits --data "
                              f"{self.root})") from exc
        if name not in doc:
            raise SchemaError(path, name, "a split name (train / val / test)",
                              f"splits {sorted(k for k in doc if isinstance(doc[k], list))}")
        return list(doc[name])

    def sequence(self, name: str) -> TestSequence:
        return TestSequence.load(self.root / "sequences" / f"{name}.npz")

    def sequences(self, split: str) -> list[TestSequence]:
        return [self.sequence(n) for n in self.split(split)]

    @functools.lru_cache(maxsize=32)  # noqa: B019  (one dataset per scoring run)
    def object_mesh(self, name: str) -> ObjectMesh:
        return ObjectMesh.load(self.root / "objects" / f"{name}.ply", name)

    @functools.lru_cache(maxsize=32)  # noqa: B019
    def distance_field(self, name: str) -> DistanceField:
        """The object's distance field, built once per mesh and cached on disk in
        ``<data>/.forcekit/benchmark/`` (keyed by the mesh file's hash)."""
        mesh_path = self.root / "objects" / f"{name}.ply"
        cache = (self.root / STAMP_DIR / "benchmark" /
                 f"field.{name}.{sha256_file(mesh_path)[:16]}.v{FIELD_VERSION}.npz")
        if cache.exists():
            with np.load(cache, allow_pickle=False) as z:
                return DistanceField(z["origin"], float(z["voxel"]), z["sdf"])
        field = build_distance_field(self.object_mesh(name))
        atomic_save_npz(cache, {"origin": field.origin, "voxel": np.float64(field.voxel),
                                "sdf": field.sdf})
        return field

    def object_table(self) -> dict:
        return json.loads((self.root / "objects" / "objects.json").read_text())

    @functools.lru_cache(maxsize=4)  # noqa: B019
    def body_model(self, model_id: str, gender: str) -> BodyModel:
        return load_body_model_by_id(model_id, gender, self.root)


NOT_CONTENT = ("provenance",)
"""A processed sequence's keys that record how it was made (the importer's code version,
the source's path), not what it holds: left out of :func:`content_sha256`"""

_CONTENT: dict[tuple[str, int, int], tuple[str, str]] = {}
"""(path, mtime ns, size) -> (content hash, obj_id): each file hashed once per process"""


def content_sha256(path: str | Path) -> tuple[str, str]:
    """(SHA-256 of a processed sequence's content, its ``obj_id``): every array but
    :data:`NOT_CONTENT`, by key, dtype, shape and bytes, in key order. Two imports of
    the same release at different commits hash alike (their files differ in the
    recorded code version); a change to anything a method trains on or is scored
    against changes it."""
    import hashlib

    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _CONTENT:
        h = hashlib.sha256()
        with np.load(path, allow_pickle=False) as z:
            for k in sorted(z.files):
                if k in NOT_CONTENT:
                    continue
                a = np.ascontiguousarray(z[k])
                h.update(f"{k}:{a.dtype.str}:{a.shape}\n".encode())
                h.update(a.tobytes())
            obj = str(z["obj_id"]) if "obj_id" in z.files else ""
        _CONTENT[key] = (h.hexdigest(), obj)
    return _CONTENT[key]


def split_hash(dataset: Dataset, split: str) -> str:
    """SHA-256 over ``split``'s sequences' content (:func:`content_sha256`) and their
    object meshes (names and bytes): what a method was trained or scored on, so that
    results from other data are recognised (``forcekit admin seed-baselines`` refuses
    them) and results from another import of the same data are not."""
    import hashlib

    names = dataset.split(split)
    seqs = {n: content_sha256(dataset.root / "sequences" / f"{n}.npz") for n in names}
    doc = {n: h for n, (h, _) in seqs.items()}
    objs = sorted({o for _, o in seqs.values()})
    doc.update({f"object:{o}": sha256_file(dataset.root / "objects" / f"{o}.ply")
                for o in objs})
    return hashlib.sha256(json.dumps({"content": doc}, sort_keys=True).encode()).hexdigest()


def legacy_split_hash(dataset: Dataset, split: str) -> str:
    """:func:`split_hash` as it was until 2026-12-24: over the sequence files' bytes,
    provenance included, so it changes with the importer's commit. Checkpoints and
    results recorded with it are still recognised (``baselines.stage.reusable_checkpoint``,
    the server's baseline seeding)."""
    import hashlib

    names = dataset.split(split)
    doc = {n: sha256_file(dataset.root / "sequences" / f"{n}.npz") for n in names}
    objs = sorted({content_sha256(dataset.root / "sequences" / f"{n}.npz")[1] for n in names})
    doc.update({f"object:{o}": sha256_file(dataset.root / "objects" / f"{o}.ply")
                for o in objs})
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
