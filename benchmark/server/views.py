"""What the server shows of a submission and its scores, by whether the phase is hidden.

A hidden phase publishes only the protocol's aggregate metrics (with their
95 % intervals) and the number of sequences scored: no per-action or
per-added-mass rows (on a small split they are per-sequence figures), no
figures of the ground truth itself (``dataset``), and not the ground truth's
SHA-256. In its place goes a *commitment*: HMAC-SHA256 of that hash under a
key only the server holds (``<state>/commitment.key``). Two scores with the same
commitment were made against the same ground truth, so a submitter can see when
the test data changed; the commitment says nothing about the data, and a host
may publish the key after a challenge so that anyone holding the released test
split can check every score's commitment.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

from benchmark import registry

KEY_FILE = "commitment.key"


def published_keys(protocol: str) -> tuple[str, ...]:
    """Score keys a hidden phase publishes for ``protocol``: every metric of the
    protocol, its ``<key>_ci95`` and ``sequences``."""
    keys = registry.keys(protocol)
    return (*keys, *(f"{k}_ci95" for k in keys), "sequences")


def public_scores(values: dict | None, protocol: str, hidden: bool) -> dict | None:
    """The score figures a submitter may see: everything of a public phase, only the
    published aggregates of a hidden one."""
    if values is None or not hidden:
        return values
    allowed = published_keys(protocol)
    return {k: values[k] for k in allowed if k in values}


def commitment_key(state: str | Path) -> bytes:
    """The server's commitment key: 32 random bytes in ``<state>/commitment.key``
    (mode 600), made on first use; every API process and worker of one state folder
    reads the same file."""
    path = Path(state) / KEY_FILE
    try:
        return bytes.fromhex(path.read_text().strip())
    except FileNotFoundError:
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{KEY_FILE}.{os.getpid()}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(32) + "\n")
    try:
        os.link(tmp, path)  # the first process to get here wins; the others read its key
    except FileExistsError:
        pass
    finally:
        tmp.unlink(missing_ok=True)
    return bytes.fromhex(path.read_text().strip())


def commitment(key: bytes, gt_sha256: str) -> str:
    """HMAC-SHA256 (hex) of a ground-truth hash under the server's key."""
    return hmac.new(key, gt_sha256.encode(), hashlib.sha256).hexdigest()


def ground_truth_fields(key: bytes, gt_sha256: str, hidden: bool) -> dict:
    """``{"gt_sha256": ...}`` for a public phase, ``{"gt_commitment": ...}`` for a hidden one."""
    if hidden:
        return {"gt_commitment": commitment(key, gt_sha256)}
    return {"gt_sha256": gt_sha256}
