"""One registry of readers: what ``forcekit inspect``, sync, the tracking stages, the
calibration and the stages' input lists use to find the reader of a file or of a
take's stream.

A reader is a :class:`Reader` subclass that says what it reads:

- ``suffixes``: file suffixes ``forcekit inspect FILE`` dispatches on (``.mvnx``);
- ``stream_kind``: the ``kind`` of a take.json stream it opens (``mvnx``), if any;
- ``role``: what the pipeline uses such a stream for: ``camera`` (RGB-D frames the
  trackers and sync read), ``suit`` (body motion with a head track, for sync and IMU
  fusion), ``camera_recording`` (a device recording with its factory calibration and
  IMU, for ``calibrate``), or ``None``;

and how: :meth:`Reader.open` (a path to the reader's object), :meth:`Reader.inspect`
(the summary ``forcekit inspect`` prints), :meth:`Reader.open_stream` and
:meth:`Reader.stream_files` (a take's stream entry to the opened stream and to the
files it reads).

Readers register themselves with :func:`register` when their module is imported.
Every module of :mod:`capture.readers` is imported on the first lookup, so a new
reader is one new module in that folder (plus its test); a reader elsewhere (a
plug-in, a test) registers when its module is imported. A take.json stream of a new
kind needs no schema change: the take schema accepts any kind of the form
``{"kind", "path"}`` beside its own ``rgbd`` image sequences.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar

from core.errors import ConfigError

ROLES = ("camera", "suit", "camera_recording")


class Reader:
    """The interface of a reader (subclass it and :func:`register` an instance)."""

    name: ClassVar[str] = ""
    """Short format name: shown by ``forcekit inspect --help`` and in errors."""
    description: ClassVar[str] = ""
    suffixes: ClassVar[tuple[str, ...]] = ()
    stream_kind: ClassVar[str | None] = None
    role: ClassVar[str | None] = None

    def open(self, path: Path) -> Any:
        """The reader's object for the file or folder ``path``."""
        raise NotImplementedError

    def inspect(self, path: Path) -> dict:
        """What ``forcekit inspect`` prints: at least ``format`` and ``path``."""
        return self.open(path).summary()

    def stream_path(self, take_dir: Path, stream: dict) -> Path:
        """The file (or folder) a take.json stream entry names."""
        return Path(take_dir) / stream["path"]

    def open_stream(self, take_dir: Path, stream: dict) -> Any:
        """A take's stream, opened."""
        return self.open(self.stream_path(take_dir, stream))

    def inspect_stream(self, take_dir: Path, stream: dict) -> dict:
        """A take's stream as ``forcekit inspect TAKE`` lists it."""
        return {"kind": stream["kind"], "path": stream.get("path"),
                "summary": self.inspect(self.stream_path(take_dir, stream))}

    def stream_files(self, take_dir: Path, stream: dict) -> list[Path]:
        """Every file the stream is read from (a stage's declared inputs)."""
        return [self.stream_path(take_dir, stream)]


_READERS: dict[str, Reader] = {}
_DISCOVERED = False


def register(reader: Reader) -> Reader:
    """Add ``reader`` (an instance) to the registry; returns it. A second reader of the
    same name replaces the first; two readers may not claim one suffix or stream kind."""
    if not reader.name:
        raise ConfigError(f"{type(reader).__name__}: a reader needs a name")
    if reader.role is not None and reader.role not in ROLES:
        raise ConfigError(f"reader {reader.name!r}: role {reader.role!r}, expected one of "
                          f"{', '.join(ROLES)} or None")
    for other in _READERS.values():
        if other.name == reader.name:
            continue
        clash = {s.lower() for s in reader.suffixes} & {s.lower() for s in other.suffixes}
        if clash or (reader.stream_kind and reader.stream_kind == other.stream_kind):
            raise ConfigError(f"reader {reader.name!r} claims "
                              f"{sorted(clash) or reader.stream_kind}, already read by "
                              f"{other.name!r}")
    _READERS[reader.name] = reader
    return reader


def _discover() -> None:
    global _DISCOVERED
    if _DISCOVERED:
        return
    _DISCOVERED = True
    import capture.readers as package

    for info in pkgutil.iter_modules(package.__path__, package.__name__ + "."):
        if info.name != __name__:
            importlib.import_module(info.name)


def readers() -> list[Reader]:
    """Every registered reader, in name order."""
    _discover()
    return [_READERS[k] for k in sorted(_READERS)]


def for_path(path: str | Path) -> Reader:
    """The reader of a file, by its suffix (case-insensitive)."""
    path = Path(path)
    suffix = path.suffix.lower()
    for r in readers():
        if suffix in (s.lower() for s in r.suffixes):
            return r
    known = ", ".join(f"{s} ({r.name})" for r in readers() for s in r.suffixes)
    raise ConfigError(f"{path}: not a format forcekit reads ({known}, or a take folder "
                      "with take.json)")


def for_kind(kind: str, where: str | Path | None = None) -> Reader:
    """The reader of take.json streams of ``kind``."""
    for r in readers():
        if r.stream_kind == kind:
            return r
    known = ", ".join(sorted(r.stream_kind for r in readers() if r.stream_kind))
    raise ConfigError(f"{where or 'take.json'}: stream kind {kind!r} has no reader "
                      f"(registered: {known})")


def streams_with_role(take_doc: dict, role: str, where: str | Path | None = None
                      ) -> list[tuple[dict, Reader]]:
    """(stream entry, its reader) of every stream of a take.json whose reader has
    ``role``; streams of unknown kinds are an error naming ``where``."""
    if role not in ROLES:
        raise ConfigError(f"role {role!r}: expected one of {', '.join(ROLES)}")
    out = []
    for s in take_doc.get("streams", []):
        r = for_kind(s.get("kind", ""), where)
        if r.role == role:
            out.append((s, r))
    return out


def stream_files(take_dir: Path, take_doc: dict, roles: Iterable[str]) -> list[Path]:
    """Every file the streams of ``roles`` of a take are read from."""
    files: list[Path] = []
    for role in roles:
        for s, r in streams_with_role(take_doc, role, Path(take_dir) / "take.json"):
            files += r.stream_files(take_dir, s)
    return files
