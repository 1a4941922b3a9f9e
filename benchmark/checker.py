"""The strict submission checker: the contract plus the split it is scored on."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.errors import SchemaError
from schemas import submission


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
                  protocol: str | None = None) -> list[SchemaError]:
    """Problems of loaded submission ``data`` against a split or trial set.

    expected : name -> frame count of the split or trial set (None: no check)
    protocol : the protocol the scores are for (None: whatever the file says)
    """
    path = Path(path)
    errors = []
    if "meta/protocol" in data and protocol is not None and \
            str(data["meta/protocol"]) != protocol:
        errors.append(SchemaError(path, "meta/protocol", f"'{protocol}'",
                                  repr(str(data["meta/protocol"]))))
    if expected is not None:
        names = submission_names(data)
        for name in sorted(set(expected) - set(names)):
            errors.append(SchemaError(path, f"{name}/joints", "a prediction for every "
                                      "sequence of the split", "the sequence is missing"))
        for name in sorted(set(names) - set(expected)):
            errors.append(SchemaError(path, f"{name}/joints", "only sequences of the split",
                                      "a sequence that is not in it"))
        for name in sorted(set(names) & set(expected)):
            t = np.asarray(data[f"{name}/joints"]).shape
            frames = t[-3] if len(t) >= 3 else None
            if frames != expected[name]:
                errors.append(SchemaError(path, f"{name}/joints", f"{expected[name]} frames "
                                          "(as the ground truth)", f"{frames} frames"))
    return errors


def check_submission(path: str | Path, expected: dict[str, int] | None = None,
                     protocol: str | None = None) -> tuple[dict[str, np.ndarray],
                                                         list[SchemaError]]:
    """Load ``path`` without pickle and list every problem (contract, then split)."""
    data, errors = load_submission(path)
    if errors and not data:
        return data, errors
    return data, errors + check_against(data, path, expected, protocol)
