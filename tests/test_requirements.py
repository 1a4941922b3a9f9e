"""The strict CI switch: a missing requirement skips, or fails when FORCEKIT_REQUIRE
names it, and a session under it stops up front with a one-line reason."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import REPO, need


def test_need_skips_or_fails_by_the_environment(monkeypatch):
    monkeypatch.delenv("FORCEKIT_REQUIRE", raising=False)
    with pytest.raises(pytest.skip.Exception):
        need("data", "not here")
    monkeypatch.setenv("FORCEKIT_REQUIRE", "postgres,data")
    with pytest.raises(pytest.fail.Exception, match="names 'data'"):
        need("data", "not here")
    monkeypatch.setenv("FORCEKIT_REQUIRE", "all")
    with pytest.raises(pytest.fail.Exception):
        need("chromium", "not here")


@pytest.mark.parametrize("env,expect", [
    ({"FORCEKIT_REQUIRE": "postgres",
      "FORCEKIT_TEST_POSTGRES": "postgresql://127.0.0.1:1/test"}, "needs postgres"),
    ({"FORCEKIT_REQUIRE": "data", "FORCEKIT_FORCE_SAMPLE": "/nonexistent"}, "needs data"),
    ({"FORCEKIT_REQUIRE": "gpu"}, "unknown requirement 'gpu'"),
])
def test_a_session_stops_up_front_with_a_one_line_reason(env, expect):
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/core/test_logs.py"], cwd=REPO, capture_output=True,
                          text=True, env={**os.environ, **env}, timeout=120)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    out = proc.stdout + proc.stderr
    assert expect in out and "Traceback" not in out and len(out.splitlines()) < 8, out
