"""The project's error types.

Library code raises these; only the CLI and the server turn them into
messages and exit codes. Every error that concerns a file says which file,
and schema errors also say which key (and frame), what was expected and what
was found, so that a user can fix the input without reading code.
"""

from __future__ import annotations

from pathlib import Path


class ForcekitError(Exception):
    """Base class of every error forcekit raises on purpose."""

    exit_code = 1


class ConfigError(ForcekitError):
    """A configuration value is missing, malformed or inconsistent."""

    exit_code = 2


class MissingDependencyError(ForcekitError):
    """An optional dependency needed by a feature is not installed."""

    def __init__(self, package: str, feature: str, install: str | None = None):
        self.package = package
        self.feature = feature
        self.install = install or f"pip install {package}"
        super().__init__(f"{feature} needs the package '{package}': {self.install}")


class SchemaError(ForcekitError):
    """A file does not match its contract.

    Parameters
    ----------
    file : path of the offending file (or folder)
    key : the key, field path or member that is wrong (``None`` for the file itself)
    expected : what the contract asks for, in words
    actual : what was found, in words
    frame : the first offending frame index, where the key is per-frame
    """

    def __init__(
        self,
        file: str | Path | None,
        key: str | None,
        expected: str,
        actual: str,
        frame: int | None = None,
    ):
        self.file = None if file is None else str(file)
        self.key = key
        self.expected = expected
        self.actual = actual
        self.frame = frame
        super().__init__(self.message())

    def message(self) -> str:
        where = self.file or "<memory>"
        if self.key is not None:
            where += f": key '{self.key}'"
        if self.frame is not None:
            where += f", frame {self.frame}"
        return f"{where}: expected {self.expected}, found {self.actual}"


class BodyModelError(ForcekitError):
    """A body-model file cannot be found, read or used."""


class StageError(ForcekitError):
    """A pipeline stage failed for one work item."""

    def __init__(self, stage: str, item: str, reason: str):
        self.stage = stage
        self.item = item
        self.reason = reason
        super().__init__(f"stage '{stage}' failed on '{item}': {reason}")


class CaptureError(ForcekitError):
    """Recordings that cannot be calibrated or synchronised: names the camera (or
    stream), the file or folder and the frame where it applies."""

    def __init__(self, what: str, reason: str, camera: str | None = None,
                 file: str | Path | None = None, frame: int | None = None):
        self.what, self.reason, self.camera = what, reason, camera
        self.file = str(file) if file is not None else None
        self.frame = frame
        where = [f"camera {camera}"] if camera else []
        if self.file:
            where.append(self.file)
        if frame is not None:
            where.append(f"frame {frame}")
        super().__init__(f"{what}: {', '.join(where) + ': ' if where else ''}{reason}")
