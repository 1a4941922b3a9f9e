"""Readers for the public FORCE release (layout in ``shared/FORMATS.md``).

- ``force_npz/<seq>.npz``: ``smpl_pose`` (T, 156) SMPL-H axis-angle,
  ``smpl_trans`` (T, 3) metres, ``obj_pose`` (T, 3) axis-angle,
  ``obj_trans`` (T, 3) metres; no frame rate (60 Hz by default).
- ``annotations_final/{seqs,objs,hands,dirs,success,weights}.txt``: one
  line per annotated sequence, the same line across the six files (CRLF).
- ``assets/*.ply`` object scans, ``assets/betas.pkl`` the subject's shape.

Translation convention: the release's ``smpl_trans`` is the position of the
**pelvis joint** (its fits centre the model on the pelvis before
translating, as BEHAVE-family code does): with it the pelvis sits at about
0.95 m and hands meet the carried objects. :func:`smpl_trans_from_pelvis`
converts to SMPL's convention (model origin at ``trans``), which the
processed sequences use.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import SchemaError

ANNOTATION_FILES = ("seqs", "objs", "hands", "dirs", "success", "weights")
HANDS = {"L": "left", "R": "right", "B": "both"}
OUTCOMES = {1: "success", 2: "dropped", 3: "failed"}
DIRECTIONS = ("L", "R", "F", "B", "")
NPZ_KEYS = {"smpl_pose": 156, "smpl_trans": 3, "obj_pose": 3, "obj_trans": 3}


@dataclass(frozen=True)
class Annotation:
    """One annotated sequence (line ``line`` of the annotation files, 1-based)."""

    sequence: str
    object_index: int
    hand_mode: str          # left | right | both
    direction: str          # L, R, F, B or '' (undocumented; kept as given)
    outcome: str            # success | dropped | failed
    added_mass_kg: float
    line: int


@dataclass
class ReleaseSequence:
    """One sequence's arrays (float64).

    poses : (T, 156) rad SMPL-H axis-angle; pelvis : (T, 3) metres (``smpl_trans``);
    obj_rot : (T, 3) rad axis-angle, object to world; obj_trans : (T, 3) metres
    """

    name: str
    path: Path
    poses: np.ndarray
    pelvis: np.ndarray
    obj_rot: np.ndarray
    obj_trans: np.ndarray

    @property
    def frames(self) -> int:
        return int(self.poses.shape[0])


@dataclass
class ReleaseIndex:
    """What a release folder holds and how annotations and npz files match."""

    root: Path
    annotations: dict[str, Annotation]
    npz: dict[str, Path]
    warnings: list[str] = field(default_factory=list)

    @property
    def matched(self) -> list[str]:
        return sorted(set(self.annotations) & set(self.npz))

    @property
    def annotated_without_npz(self) -> list[str]:
        return sorted(set(self.annotations) - set(self.npz))

    @property
    def npz_without_annotation(self) -> list[str]:
        return sorted(set(self.npz) - set(self.annotations))


def _lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise SchemaError(path, None, "an annotation file", "no such file") from exc
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [line.strip() for line in lines]


def read_annotations(release: str | Path) -> tuple[dict[str, Annotation], list[str]]:
    """Parse ``annotations_final/``; returns annotations by sequence and warnings."""
    folder = Path(release) / "annotations_final"
    cols = {name: _lines(folder / f"{name}.txt") for name in ANNOTATION_FILES}
    n = len(cols["seqs"])
    for name, lines in cols.items():
        if len(lines) != n:
            raise SchemaError(folder / f"{name}.txt", None,
                              f"{n} lines (one per sequence, as seqs.txt)", f"{len(lines)} lines")
    out: dict[str, Annotation] = {}
    warnings = []
    for i in range(n):
        seq = cols["seqs"][i]
        where = f"line {i + 1} (sequence {seq})"

        def bad(name: str, expected: str, line=i, where=where) -> SchemaError:
            return SchemaError(folder / f"{name}.txt", where, expected, repr(cols[name][line]))

        if not seq:
            raise bad("seqs", "a sequence name")
        try:
            obj = int(cols["objs"][i])
        except ValueError as exc:
            raise bad("objs", "an object index (integer)") from exc
        if cols["hands"][i] not in HANDS:
            raise bad("hands", "L, R or B")
        if cols["dirs"][i] not in DIRECTIONS:
            raise bad("dirs", "L, R, F, B or empty")
        try:
            outcome = OUTCOMES[int(cols["success"][i])]
        except (ValueError, KeyError) as exc:
            raise bad("success", "1 (success), 2 (dropped) or 3 (failed)") from exc
        try:
            mass = float(cols["weights"][i])
        except ValueError as exc:
            raise bad("weights", "an added mass in kg") from exc
        if not np.isfinite(mass) or mass < 0:
            raise bad("weights", "an added mass >= 0 kg")
        if seq in out:
            warnings.append(f"{folder / 'seqs.txt'}: sequence {seq} annotated twice "
                            f"(lines {out[seq].line} and {i + 1}); using line {i + 1}")
        out[seq] = Annotation(seq, obj, HANDS[cols["hands"][i]], cols["dirs"][i], outcome,
                              mass, i + 1)
    return out, warnings


def scan_release(release: str | Path) -> ReleaseIndex:
    """Index a release folder (annotations + ``force_npz/``)."""
    root = Path(release)
    if not (root / "force_npz").is_dir():
        raise SchemaError(root, "force_npz", "a FORCE release folder with force_npz/",
                          "no force_npz/ folder")
    annotations, warnings = read_annotations(root)
    npz = {p.stem: p for p in sorted((root / "force_npz").glob("*.npz"))}
    return ReleaseIndex(root, annotations, npz, warnings)


def read_sequence(path: str | Path) -> ReleaseSequence:
    """Read and check one ``force_npz`` file (keys, shapes, lengths, finite values)."""
    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise SchemaError(path, None, "a FORCE release .npz", f"unreadable data ({exc})") from exc
    with z:
        arrays = {}
        for key, width in NPZ_KEYS.items():
            if key not in z.files:
                raise SchemaError(path, key, f"(T, {width}) float", "the key is missing")
            arr = np.asarray(z[key], dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] != width:
                raise SchemaError(path, key, f"shape (T, {width})", f"shape {arr.shape}")
            arrays[key] = arr
    t = arrays["smpl_pose"].shape[0]
    if t < 2:
        raise SchemaError(path, "smpl_pose", "at least 2 frames", f"{t}")
    for key, arr in arrays.items():
        if arr.shape[0] != t:
            raise SchemaError(path, key, f"{t} frames (as smpl_pose)", f"{arr.shape[0]} frames")
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise SchemaError(path, key, "finite values", "NaN or inf", frame=int(np.argmax(bad)))
    return ReleaseSequence(path.stem, path, arrays["smpl_pose"], arrays["smpl_trans"],
                           arrays["obj_pose"], arrays["obj_trans"])


class _SafeUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in {("numpy.core.multiarray", "_reconstruct"),
                              ("numpy._core.multiarray", "_reconstruct"),
                              ("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode")}:
            return super().find_class(module.replace("numpy.core", "numpy._core"), name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def read_betas(path: str | Path) -> tuple[np.ndarray, str]:
    """``assets/betas.pkl``: (10,) SMPL shape coefficients and the gender."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = _SafeUnpickler(fh, encoding="latin1").load()
    except FileNotFoundError as exc:
        raise SchemaError(path, None, "the subject's betas.pkl", "no such file") from exc
    except (pickle.UnpicklingError, EOFError, ValueError) as exc:
        raise SchemaError(path, None, "a pickled dict with 'beta'", str(exc)) from exc
    if not isinstance(data, dict) or "beta" not in data:
        raise SchemaError(path, "beta", "a dict with key 'beta'", type(data).__name__)
    betas = np.asarray(data["beta"], dtype=np.float64).reshape(-1)
    gender = str(data.get("gender", "neutral"))
    return betas, gender if gender in ("male", "female", "neutral") else "neutral"


def smpl_trans_from_pelvis(pelvis: np.ndarray, rest_pelvis: np.ndarray) -> np.ndarray:
    """SMPL ``trans`` (model origin) from pelvis positions.

    pelvis : (T, 3) metres, world; rest_pelvis : (3,) the model's rest pelvis joint
    (with the shape used). Returns (T, 3): ``pelvis - rest_pelvis`` (the root
    rotation turns about the pelvis, so this is exact).
    """
    return pelvis - rest_pelvis
