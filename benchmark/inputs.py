"""The inputs package of a split: what a method needs to make a submission for it
while its ground truth stays hidden.

:func:`write_inputs` writes ``<data>/inputs/<split>/``: one
:mod:`schemas.inputs` file per sequence (the offline protocol's givens, no body
motion), ``trials.json`` (the online protocol's trials) and ``manifest.json``
(size and SHA-256 of each file, and of the object table and meshes it needs,
paths relative to the dataset folder). The server offers it as the download
package ``<split>-inputs``; :func:`read_episodes` turns a downloaded package
back into the offline episodes a :class:`~benchmark.controller.Controller` runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from benchmark.controller import CONTROL_KEYS, Episode, offline_episode
from benchmark.data import Dataset
from core.atomic_io import atomic_save_npz, atomic_write_json
from core.errors import SchemaError
from core.hashing import sha256_file
from schemas import inputs as contract

INPUTS_DIR = "inputs"
MANIFEST = "manifest.json"
SUFFIX = "-inputs"


def package_name(split: str) -> str:
    """The download package of a split's inputs: ``<split>-inputs``."""
    return f"{split}{SUFFIX}"


def inputs_arrays(seq) -> dict[str, np.ndarray]:
    """The inputs file's arrays for one processed sequence (see :mod:`schemas.inputs`)."""
    poses = np.asarray(seq["poses"], dtype=np.float32)
    out = {"schema_version": np.array(contract.VERSION),
           "sequence_id": np.array(seq.name), "fps": np.array(float(seq.fps)),
           "frames": np.array(int(seq.frames)), "obj_id": np.array(str(seq["obj_id"])),
           "body_model": np.array(str(seq["body_model"])),
           "gender": np.array(str(seq["gender"])),
           "betas": np.asarray(seq["betas"], dtype=np.float32),
           "init_joints": np.asarray(seq["joints"][0], dtype=np.float32),
           "init_poses": poses[0]}
    for k in CONTROL_KEYS:
        out[f"control/{k}"] = poses[:, :3] if k == "root_orient" else np.asarray(seq[k])
    return out


def write_inputs(data: str | Path, split: str = "test") -> Path:
    """Write the inputs package of ``split`` under ``<data>/inputs/<split>/`` (files of
    sequences no longer in the split are removed); returns its manifest."""
    from benchmark.scoring import online_trials

    ds = Dataset(data)
    root = ds.root
    out = root / INPUTS_DIR / split
    out.mkdir(parents=True, exist_ok=True)
    names = ds.split(split)
    for old in out.glob("*.npz"):
        if old.stem not in names:
            old.unlink()
    for seq in ds.sequences(split):
        arrays = inputs_arrays(seq)
        errors = contract.CONTRACT.validate(arrays, f"{out}/{seq.name}.npz")
        if errors:
            raise errors[0]
        atomic_save_npz(out / f"{seq.name}.npz", arrays)
    atomic_write_json(out / "trials.json", online_trials(ds).to_json())
    files = sorted(out.glob("*.npz")) + [out / "trials.json"]
    files += sorted(p for p in (root / "objects").rglob("*") if p.is_file())
    entries = [{"path": p.relative_to(root).as_posix(), "size": p.stat().st_size,
                "sha256": sha256_file(p)} for p in files]
    return atomic_write_json(out / MANIFEST, {"package": package_name(split), "split": split,
                                              "schema": contract.VERSION, "files": entries})


def package_files(data: str | Path, package: str) -> list[dict] | None:
    """Manifest entries ``{path, size, sha256}`` of inputs package ``package``
    (``<split>-inputs``), or ``None`` when ``package`` is not an inputs package."""
    if not package.endswith(SUFFIX) or len(package) == len(SUFFIX):
        return None
    split = package[:-len(SUFFIX)]
    path = Path(data) / INPUTS_DIR / split / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except json.JSONDecodeError as exc:
        raise SchemaError(path, None, "a JSON manifest", f"unreadable ({exc})") from exc
    allowed = (f"{INPUTS_DIR}/{split}/", "objects/")
    out = []
    for e in doc.get("files", []):
        rel = str(e["path"])
        if not rel.startswith(allowed) or ".." in Path(rel).parts:
            raise SchemaError(path, rel, f"a path under {' or '.join(allowed)}", rel)
        out.append({"path": rel, "size": int(e["size"]), "sha256": str(e["sha256"])})
    return out


def offline_episodes(ds: Dataset, split: str) -> list[Episode]:
    """The offline episodes of ``split``: from its sequences when the folder has them,
    else from the split's inputs package downloaded into it (``inputs/<split>/``, a
    hidden test split's way to a method)."""
    package = ds.root / INPUTS_DIR / split
    names = ds.split(split)
    if any(package.glob("*.npz")) and not all(
            (ds.root / "sequences" / f"{n}.npz").is_file() for n in names):
        return read_episodes(package)
    return [offline_episode(s) for s in ds.sequences(split)]


def read_episodes(folder: str | Path) -> list[Episode]:
    """The offline episodes of a downloaded inputs package (``<out>/inputs/<split>``),
    checked against :mod:`schemas.inputs`, in name order."""
    folder = Path(folder)
    paths = sorted(folder.glob("*.npz"))
    if not paths:
        raise SchemaError(folder, None, "inputs files (<sequence>.npz)", "none")
    episodes = []
    for p in paths:
        data, errors = contract.CONTRACT.load(p, 2**31)
        errors = errors or contract.CONTRACT.validate(data, str(p))
        if errors:
            raise errors[0]
        control = {k: np.asarray(data[f"control/{k}"]) for k in CONTROL_KEYS}
        episodes.append(Episode(str(data["sequence_id"]), "offline", float(data["fps"]),
                                int(data["frames"]), str(data["obj_id"]),
                                np.asarray(data["init_joints"], np.float64),
                                np.asarray(data["init_poses"], np.float64), control))
    return episodes
