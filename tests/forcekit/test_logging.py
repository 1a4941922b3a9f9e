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


def test_library_code_logs_through_its_packages_logger(tmp_path):
    """The runner logs each stage's plan, failures and summary as ``core.runner``; a
    failing item is a warning naming it."""
    import io

    import pytest

    from core.errors import StageError
    from core.logs import setup_logging
    from core.runner import run_stage
    from tests.forcekit.counting_stage import CountingConfig, CountingStage

    src = tmp_path / "src"
    src.mkdir()
    for name in ("a", "b"):
        (src / f"{name}.txt").write_text(name)
    stream = io.StringIO()
    setup_logging("INFO", json_lines=True, stream=stream)
    try:
        with pytest.raises(StageError):
            run_stage(CountingStage(), CountingConfig(src=src, out=tmp_path / "o", fail="b"))
        run_stage(CountingStage(), CountingConfig(src=src, out=tmp_path / "o"))
    finally:
        setup_logging("WARNING")
    docs = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert {d["logger"] for d in docs} == {"core.runner"}
    events = [(d["level"], d["event"]) for d in docs]
    assert ("info", "counting: 2 item(s), 0 up to date, 2 to run (local, 1 worker(s))") in events
    assert any(lv == "warning" and e == "counting: b failed: ValueError: cannot process b"
               for lv, e in events)
    assert ("info", "counting: 2 item(s), 1 up to date, 1 to run (local, 1 worker(s))") in events
