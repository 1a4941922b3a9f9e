"""Load SMPL / SMPL-H model files (``.pkl`` and ``.npz``) and find them.

The official ``.pkl`` files are Python 2 pickles that reference ``chumpy``
(for ``shapedirs`` and friends) and old ``scipy.sparse`` module paths (for
``J_regressor``). They are read here with a restricted unpickler that maps
chumpy objects to their stored arrays and rebuilds sparse matrices from
their fields, so chumpy is never needed and no other class can be loaded.

Where the files live: ``FORCEKIT_BODY_MODELS`` names a folder (searched
recursively, file names matched case-insensitively) or a single model file.
Recognised names: ``SMPLH_{MALE,FEMALE,NEUTRAL}.pkl|.npz``,
``smplh/<gender>/model.npz`` (AMASS), ``SMPL_{MALE,FEMALE,NEUTRAL}.pkl|.npz``,
``basicmodel_{m,f,neutral}_lbs_10_207_0_v1.*.pkl`` (SMPL website).
Without any of them the built-in stand-in body is used.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from core.body.model import BodyModel
from core.errors import BodyModelError

ENV_VAR = "FORCEKIT_BODY_MODELS"
KINDS = ("auto", "smplh", "smpl", "standin")
GENDERS = ("neutral", "male", "female")


class _ChumpyObject:
    """Stand-in for any chumpy class: keeps the pickled state."""

    chumpy_class = "chumpy"

    def __setstate__(self, state):
        self.__dict__["_state"] = state


class _SparseObject:
    """Stand-in for a pickled scipy.sparse matrix of any scipy version."""

    sparse_class = "csc_matrix"

    def __setstate__(self, state):
        self.__dict__["_state"] = state


_SAFE = {
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"), ("copy_reg", "_reconstructor"),
    ("copyreg", "_reconstructor"), ("__builtin__", "object"), ("builtins", "object"),
    ("_codecs", "encode"), ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"), ("__builtin__", "set"), ("builtins", "set"),
}


class _ModelUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if module == "chumpy" or module.startswith("chumpy."):
            return type(name, (_ChumpyObject,), {"chumpy_class": f"{module}.{name}"})
        if module.startswith("scipy.sparse"):
            return type(name, (_SparseObject,), {"sparse_class": name})
        if (module, name) in _SAFE:
            if module.startswith("numpy.core"):
                module = "numpy._core" + module[len("numpy.core"):]
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a model file")


def _unwrap(obj: Any, key: str, source: Path) -> Any:
    if isinstance(obj, _ChumpyObject):
        state = obj.__dict__.get("_state", {})
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        raise BodyModelError(f"{source}: key '{key}' is a {obj.chumpy_class} object without "
                             "stored values ('x'); re-export the model with plain arrays")
    if isinstance(obj, _SparseObject):
        import scipy.sparse as sp

        st = obj.__dict__.get("_state", {})
        try:
            shape = tuple(st.get("_shape") or st.get("shape"))
            cls = {"csc_matrix": sp.csc_matrix, "csr_matrix": sp.csr_matrix}[obj.sparse_class]
            return cls((st["data"], st["indices"], st["indptr"]), shape=shape).toarray()
        except (KeyError, TypeError) as exc:
            raise BodyModelError(f"{source}: key '{key}' is a sparse matrix "
                                 f"({obj.sparse_class}) that cannot be rebuilt: {exc}") from exc
    return obj


def read_pickle_model(path: str | Path) -> dict[str, Any]:
    """The dict of an official SMPL / SMPL-H ``.pkl``, chumpy objects as numpy arrays."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = _ModelUnpickler(fh, encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
        raise BodyModelError(f"{path}: not a readable SMPL-family pickle: {exc}") from exc
    if not isinstance(data, dict):
        raise BodyModelError(f"{path}: expected a dict of arrays, found {type(data).__name__}")
    return {k: _unwrap(v, k, path) for k, v in data.items()}


def read_npz_model(path: str | Path) -> dict[str, Any]:
    """The arrays of a SMPL-family ``.npz`` (loaded without pickle)."""
    path = Path(path)
    out = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                try:
                    out[k] = z[k]
                except ValueError:  # object array (e.g. metadata): not part of the model
                    continue
    except (OSError, ValueError) as exc:
        raise BodyModelError(f"{path}: not a readable .npz: {exc}") from exc
    return out


def _text(value: Any, default: str) -> str:
    if value is None:
        return default
    arr = np.asarray(value)
    return str(arr.item()) if arr.ndim == 0 else default


def _gender_from_name(path: Path) -> str:
    """Gender from an official file name (``SMPLH_FEMALE.pkl``, ``basicmodel_m_...``,
    ``smplh/male/model.npz``); ``neutral`` when it says nothing."""
    text = "/".join(Path(path).parts[-2:]).lower()
    for token, gender in (("female", "female"), ("neutral", "neutral"), ("male", "male"),
                          ("basicmodel_f_", "female"), ("basicmodel_m_", "male")):
        if token in text:
            return gender
    return "neutral"


def model_from_arrays(data: dict[str, Any], source: Path, name: str | None = None) -> BodyModel:
    """Build a :class:`BodyModel` from SMPL-layout arrays.

    Keys: ``v_template`` (V,3), ``shapedirs`` (V,3,S), ``posedirs`` (V,3,P),
    ``J_regressor`` (J,V), ``weights`` (V,J), ``kintree_table`` (2,J), ``f`` (F,3);
    optional ``model_type``, ``gender`` and ``name`` strings.
    """
    missing = [k for k in ("v_template", "shapedirs", "J_regressor", "weights",
                           "kintree_table", "f") if k not in data]
    if missing:
        raise BodyModelError(f"{source}: missing key(s) {missing}; found {sorted(data)}")
    jreg = data["J_regressor"]
    jreg = jreg.toarray() if hasattr(jreg, "toarray") else np.asarray(jreg)
    kt = np.asarray(data["kintree_table"]).astype(np.int64)
    parents = kt[0].copy()
    parents[0] = -1
    j = parents.shape[0]
    kind = _text(data.get("model_type"), {24: "smpl", 52: "smplh"}.get(j, f"{j}-joint"))
    if j not in (24, 52):
        raise BodyModelError(f"{source}: {j} joints; forcekit supports SMPL (24) and "
                             "SMPL-H (52) models")
    posedirs = data.get("posedirs")
    if posedirs is not None:
        posedirs = np.asarray(posedirs, dtype=np.float64)
        if posedirs.size == 0 or not np.any(posedirs):
            posedirs = None
    gender = _text(data.get("gender"), _gender_from_name(source))
    if gender in ("m", "f"):
        gender = {"m": "male", "f": "female"}[gender]
    return BodyModel(
        name=name or _text(data.get("name"), f"{kind}-{gender}"),
        kind=kind,
        gender=gender,
        v_template=np.asarray(data["v_template"], dtype=np.float64),
        shapedirs=np.asarray(data["shapedirs"], dtype=np.float64),
        posedirs=posedirs,
        J_regressor=np.asarray(jreg, dtype=np.float64),
        weights=np.asarray(data["weights"], dtype=np.float64),
        parents=parents,
        faces=np.asarray(data["f"]).astype(np.int64),
        source=str(source),
    )


def load_model_file(path: str | Path) -> BodyModel:
    """Load a ``.pkl`` or ``.npz`` SMPL / SMPL-H / stand-in model file."""
    path = Path(path)
    if not path.is_file():
        raise BodyModelError(f"{path}: body model file not found")
    if path.suffix == ".pkl":
        data = read_pickle_model(path)
    elif path.suffix == ".npz":
        data = read_npz_model(path)
    else:
        raise BodyModelError(f"{path}: expected a .pkl or .npz body model, found "
                             f"'{path.suffix}'")
    return model_from_arrays(data, path)


def _candidates(kind: str, gender: str) -> list[str]:
    g, G = gender.lower(), gender.upper()
    short = {"male": "m", "female": "f", "neutral": "neutral"}[g]
    if kind == "smplh":
        return [f"smplh_{g}.pkl", f"smplh_{g}.npz", f"smplh/{g}/model.npz",
                f"smplh/smplh_{g}.pkl", f"smplh/smplh_{g}.npz"]
    return [f"smpl_{g}.pkl", f"smpl_{g}.npz", f"basicmodel_{short}_lbs_10_207_0_v1.0.0.pkl",
            f"basicmodel_{short}_lbs_10_207_0_v1.1.0.pkl", f"smpl/smpl_{G.lower()}.pkl"]


def find_body_model(kind: str = "smplh", gender: str = "neutral",
                    root: str | Path | None = None) -> Path | None:
    """Path of a model file of ``kind`` and ``gender`` under ``root``
    (default: ``$FORCEKIT_BODY_MODELS``), or ``None``."""
    root = root if root is not None else os.environ.get(ENV_VAR)
    if not root:
        return None
    root = Path(root)
    if root.is_file():
        return root
    if not root.is_dir():
        raise BodyModelError(f"{ENV_VAR}={root}: no such file or folder")
    wanted = _candidates(kind, gender)
    files = {str(p.relative_to(root)).lower().replace(os.sep, "/"): p
             for p in root.rglob("*") if p.suffix in (".pkl", ".npz")}
    for cand in wanted:
        for rel, p in sorted(files.items()):
            if rel == cand or rel.endswith("/" + cand):
                return p
    return None


def load_body_model(kind: str = "auto", gender: str = "neutral",
                    root: str | Path | None = None) -> BodyModel:
    """The body model to use.

    kind : ``auto`` (SMPL-H, else SMPL, found through ``FORCEKIT_BODY_MODELS``,
        else the stand-in), ``smplh``, ``smpl`` (an error if not found) or ``standin``.
    gender : ``neutral``, ``male`` or ``female`` (SMPL-H ships no neutral
        model: ``auto`` falls back to ``male`` with a neutral request).
    """
    if kind not in KINDS:
        raise BodyModelError(f"body model kind must be one of {KINDS}, got '{kind}'")
    if gender not in GENDERS:
        raise BodyModelError(f"gender must be one of {GENDERS}, got '{gender}'")
    if kind == "standin":
        from core.body.standin import load_standin

        return load_standin()
    tries = ["smplh", "smpl"] if kind == "auto" else [kind]
    for k in tries:
        genders = [gender, "male"] if (kind == "auto" and gender == "neutral") else [gender]
        for g in genders:
            path = find_body_model(k, g, root)
            if path is not None:
                return load_model_file(path)
    if kind == "auto":
        from core.body.standin import load_standin

        return load_standin()
    where = root or os.environ.get(ENV_VAR) or f"(unset {ENV_VAR})"
    raise BodyModelError(f"no {kind} {gender} model file found in {where}; "
                         f"expected one of {_candidates(kind, gender)}")


def load_body_model_by_id(model_id: str, gender: str = "neutral",
                          source: str | Path = "") -> BodyModel:
    """The body model recorded as ``name@hash`` in an output (the stand-in, or the
    SMPL files in ``FORCEKIT_BODY_MODELS``); an error when the model found differs."""
    from core.body.standin import STANDIN_NAME

    name, _, digest = model_id.partition("@")
    kind = "standin" if name == STANDIN_NAME else "auto"
    model = load_body_model(kind, gender if kind == "auto" else "neutral")
    if model.hash != digest:
        raise BodyModelError(f"{source or 'data'}: made with body model {model_id}, but the "
                             f"model available is {model.id} ({model.source})")
    return model
