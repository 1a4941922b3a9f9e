import sys

import pytest

from core.errors import MissingDependencyError
from core.optional import require


def test_missing_optional_dependency_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pymeshlab", None)
    with pytest.raises(MissingDependencyError, match="pip install pymeshlab"):
        require("pymeshlab", "cleaning meshes")
    assert require("json", "reading JSON").loads("1") == 1
