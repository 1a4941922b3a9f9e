"""The ``forcekit`` command line, the stage runner and the wiring between packages."""

from importlib import metadata

try:
    __version__ = metadata.version("forcekit")
except metadata.PackageNotFoundError:  # running from a source tree without install
    __version__ = "0+unknown"
