"""The strict submission checker: the contract plus the split it is scored on."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from core.errors import SchemaError
from schemas import submission
from schemas.npz_contract import EXTRA_PREFIX, ArrayHeader, read_headers


def submission_names(data: dict[str, np.ndarray]) -> list[str]:
    """Sequence / trial names present in a submission."""
    return sorted({k.rsplit("/", 1)[0] for k in data if k.endswith("/joints")
                   and not k.startswith(submission.META)})


def load_submission(path: str | Path, max_unpacked_bytes: int | None = None
                    ) -> tuple[dict[str, np.ndarray], list[SchemaError]]:
    """Load ``path`` without pickle and check it against the submission contract.

    max_unpacked_bytes : refuse (before decompressing anything) an archive whose arrays
        would take more than this (see :func:`schemas.npz_contract.inspect_archive`)
    """
    data, errors = submission.CONTRACT.load(path, max_unpacked_bytes)
    if errors and not data:
        return data, errors
    return data, errors + submission.CONTRACT.validate(data, str(path))


def check_against(data: dict[str, np.ndarray], path: str | Path,
                  expected: dict[str, int] | None = None,
                  protocol: str | None = None, num_betas: int | None = None
                  ) -> list[SchemaError]:
    """Problems of submission ``data`` against a split or trial set: loaded arrays, or
    the :class:`~schemas.npz_contract.ArrayHeader` of each member (names and shapes
    only; see :func:`check_headers`).

    expected : name -> frame count of the split or trial set (None: no check)
    protocol : the protocol the scores are for (None: whatever the file says)
    num_betas : shape coefficients of the dataset's body model (None: no check);
        ``betas`` may have fewer (zero: the mean shape), never more
    """
    path = Path(path)
    errors = []
    meta = data.get("meta/protocol")
    if meta is not None and protocol is not None and not isinstance(meta, ArrayHeader) \
            and str(meta) != protocol:
        errors.append(SchemaError(path, "meta/protocol", f"'{protocol}'", repr(str(meta))))
    if num_betas is not None:
        for key in sorted(k for k in data if k.endswith("/betas") and not k.startswith(
                submission.META)):
            b = data[key].shape[-1] if data[key].shape else 0
            if b > num_betas:
                errors.append(SchemaError(path, key, f"at most {num_betas} shape "
                                          "coefficients (the dataset's body model)",
                                          f"{b}"))
    if expected is not None:
        names = submission_names(data)
        for name in sorted(set(expected) - set(names)):
            errors.append(SchemaError(path, f"{name}/joints", "a prediction for every "
                                      "sequence of the split", "the sequence is missing"))
        for name in sorted(set(names) - set(expected)):
            errors.append(SchemaError(path, f"{name}/joints", "only sequences of the split",
                                      "a sequence that is not in it"))
        for name in sorted(set(names) & set(expected)):
            t = data[f"{name}/joints"].shape
            frames = t[-3] if len(t) >= 3 else None
            if frames != expected[name]:
                errors.append(SchemaError(path, f"{name}/joints", f"{expected[name]} frames "
                                          "(as the ground truth)", f"{frames} frames"))
    return errors


PROTOCOL_KEY = "meta/protocol"
MAX_FREE_BYTES = 1 << 20
"""Largest ``meta/*`` or ``extra/*`` member the checker accepts (the contract leaves
their content free, not their size)."""


def read_small_string(path: str | Path, key: str, header: ArrayHeader | None) -> str | None:
    """A scalar string member (at most 100 characters) such as ``meta/protocol``, read
    alone; ``None`` when ``header`` says it is something else."""
    import zipfile

    if header is None or header.shape != () or header.dtype.kind != "U" or \
            header.dtype.itemsize > 400:
        return None
    with zipfile.ZipFile(path) as zf, zf.open(key + ".npy") as fh:
        return str(np.lib.format.read_array(fh, allow_pickle=False))


def check_file(path: str | Path, expected_of=None, protocol: str | None = None,
               max_unpacked_bytes: int = 2**31, num_betas: int | None = None,
               gate=contextlib.nullcontext) -> tuple[dict[str, str], list[SchemaError]]:
    """Check a submission file in the order that keeps a hostile one cheap, and return
    its ``meta/*`` strings and every problem:

    1. the zip directory and ``.npy`` headers alone, before anything is decompressed
       (:func:`~schemas.npz_contract.read_headers`: zip oddities, pickles, bombs);
    2. ``meta/protocol`` (one tiny member), then keys, dtypes and shapes against the
       contract, member names against the split's sequences and frame counts, samples
       within the cap and ``betas`` within the body model (:func:`check_against` on the
       headers);
    3. only then the values, one array at a time (finiteness, ranges, choices).

    expected_of : ``protocol -> {name: frames}``, a fixed ``{name: frames}``, or None
    protocol : the protocol the file must be for (None: whatever it says)
    gate : a context manager entered around step 3 only (the server bounds how many
        value checks run at once with it; steps 1 and 2 cost next to nothing)
    """
    path = Path(path)
    headers, errors = read_headers(path, max_unpacked_bytes)
    if errors:
        return {}, errors
    try:
        said = read_small_string(path, PROTOCOL_KEY, headers.get(PROTOCOL_KEY))
    except Exception as exc:  # noqa: BLE001 - any failure to read it is the file's
        return {}, [SchemaError(path, PROTOCOL_KEY, "a readable string", f"{exc}"[:200])]
    expected = expected_of
    if callable(expected_of):
        expected = expected_of(said) if said in submission.PROTOCOLS else None
    errors = submission.CONTRACT.validate_headers(headers, str(path))
    errors += submission._has_sequences(headers, str(path))
    for key, h in headers.items():
        size = int(np.prod(h.shape, dtype=np.int64)) * h.dtype.itemsize
        if key.startswith((submission.META, EXTRA_PREFIX)) and size > MAX_FREE_BYTES:
            errors.append(SchemaError(path, key, f"at most {MAX_FREE_BYTES // 1024} KiB",
                                      f"{size} bytes"))
    errors += check_against(headers, path, expected, None, num_betas)
    if said is not None and protocol is not None and said != protocol:
        errors.append(SchemaError(path, PROTOCOL_KEY, f"'{protocol}'", repr(said)))
    if errors:
        return {}, errors
    with gate():
        kept, errors = submission.CONTRACT.check_values(
            path, headers, keep=lambda k: headers[k].shape == () and (
                k.startswith(submission.META) or k == "schema_version"))
    if errors:
        return {}, errors
    version = kept.get("schema_version")
    if version is not None and str(version) != submission.VERSION:
        return {}, [SchemaError(path, "schema_version", f"'{submission.VERSION}'",
                                f"'{version}'")]
    return {k[len(submission.META):]: str(v) for k, v in kept.items()
            if k.startswith(submission.META)}, []


def check_submission(path: str | Path, expected: dict[str, int] | None = None,
                     protocol: str | None = None) -> tuple[dict[str, np.ndarray],
                                                         list[SchemaError]]:
    """Load ``path`` without pickle and list every problem (contract, then split)."""
    data, errors = load_submission(path)
    if errors and not data:
        return data, errors
    return data, errors + check_against(data, path, expected, protocol)
