"""Atomic file writes: write to a temporary file beside the target, then rename.

A reader never sees a half-written file, and a killed writer leaves at most a
``.tmp-*`` file behind (which the stage runner ignores and later overwrites),
never a truncated output under the real name.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

TMP_PREFIX = ".tmp-"


def _umask() -> int:
    """The process's umask, read without changing it where the system says it
    (Linux); elsewhere set and restored at once."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _publish(tmp: str | Path) -> None:
    """Give a finished temporary file the mode a plain ``open`` would have (0666 less
    the umask: 0644 by default): ``mkstemp`` makes it 0600, which would leave every
    output readable by its owner only, so that a dataset folder could not be shared or
    served by another user."""
    os.chmod(tmp, 0o666 & ~_umask())


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "wb", durable: bool = True
                 ) -> Iterator[IO[Any]]:
    """Open a temporary file for writing; on success rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is untouched.
    durable : fsync the file before the rename (a power cut cannot leave it empty).
        ``False`` is for bulk writers of many small files that flush once at the end
        (:func:`flush_to_disk`) before they write the file that makes the set valid
        (the simulator's images, before its ``take.json``); the rename stays atomic.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    try:
        with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        _publish(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def flush_to_disk() -> None:
    """Write every file written so far to disk (``sync``): one call after many
    ``durable=False`` writes costs a fraction of an fsync per file."""
    os.sync()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) for writers that take a file
    name (USD, video encoders); renamed to ``path`` on success, removed on error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.stem + ".", suffix=path.suffix,
                               dir=path.parent)
    os.close(fd)
    os.unlink(tmp)
    try:
        yield Path(tmp)
        _publish(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically and return the path (``durable``: see
    :func:`atomic_write`)."""
    with atomic_write(path, "wb", durable) as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically and return the path."""
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def read_json(path: str | Path) -> Any:
    """A JSON document; an unreadable or malformed file is a ConfigError naming it."""
    from core.errors import ConfigError

    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from exc


def atomic_write_json(path: str | Path, obj: Any, indent: int = 2) -> Path:
    """Write ``obj`` as JSON (sorted keys, trailing newline) atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=True) + "\n")


ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
"""The time stamp of every NPZ member forcekit writes, so that the same arrays give the
same bytes (``np.savez`` stamps members with the current time)."""


def npz_bytes(arrays: Mapping[str, Any], compress: bool = True) -> bytes:
    """The bytes of an NPZ of ``arrays``, reproducible: members in the given order, each
    stamped with :data:`ZIP_EPOCH`, written with ``allow_pickle=False``."""
    import zipfile

    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for key, value in arrays.items():
            arr = np.asarray(value)
            if arr.dtype == object:
                raise TypeError(f"refusing to write object array for key '{key}' "
                                "(would need pickle)")
            info = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_EPOCH)
            info.compress_type = method
            info.external_attr = 0o600 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def atomic_save_npz(path: str | Path, arrays: Mapping[str, Any], compress: bool = True) -> Path:
    """Save ``arrays`` as an NPZ atomically and reproducibly (:func:`npz_bytes`);
    object arrays are refused.

    Strings should be passed as ``str`` (stored as 0-d unicode arrays), never
    as Python objects, so that every file forcekit writes loads with
    ``allow_pickle=False``.
    """
    return atomic_write_bytes(path, npz_bytes(arrays, compress))
