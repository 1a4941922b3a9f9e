"""DESIGN.md's layout rule: each package imports only the packages above it."""

import ast
from pathlib import Path

import pytest

from tests.conftest import REPO

ORDER = ["core", "schemas", "capture", "processing", "augmentation", "benchmark", "baselines",
         "forcekit"]
ALLOWED = {
    "core": set(),
    "schemas": {"core"},
    "capture": {"core", "schemas"},
    "processing": {"core", "schemas", "capture"},
    "augmentation": {"core", "schemas", "processing"},
    "benchmark": {"core", "schemas"},
    "baselines": {"core", "schemas", "benchmark"},
    "forcekit": set(ORDER),
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names & set(ORDER)


@pytest.mark.parametrize("package", ORDER)
def test_package_imports_follow_design(package):
    for path in (REPO / package).rglob("*.py"):
        bad = _imports(path) - ALLOWED[package] - {package}
        assert not bad, f"{path.relative_to(REPO)} imports {sorted(bad)}"


def test_every_design_package_exists():
    for package in ORDER:
        assert (REPO / package / "__init__.py").is_file(), package


@pytest.mark.parametrize("package", ["core", "schemas", "processing", "augmentation"])
def test_library_tests_use_the_library_not_the_cli(package):
    """A library package's tests call its functions (pipelines included), never the
    ``forcekit`` CLI package: what they test can be called without it."""
    for path in (REPO / "tests" / package).rglob("*.py"):
        bad = _imports(path) & {"forcekit"}
        assert not bad, f"{path.relative_to(REPO)} imports the forcekit package"
