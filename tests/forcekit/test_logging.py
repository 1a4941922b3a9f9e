"""The CLI's --log-level / --log-json reach every package's logger."""

from __future__ import annotations

import json
import logging


def test_the_cli_sets_up_every_packages_logger(capsys):
    from forcekit.cli import main

    assert main(["--log-level", "info", "--log-json", "body", "info"]) == 0
    log = logging.getLogger("processing.some_module")
    log.info("hello %s", "world")
    err = capsys.readouterr().err.strip().splitlines()
    doc = json.loads(err[-1])
    assert doc["event"] == "hello world" and doc["logger"] == "processing.some_module"
