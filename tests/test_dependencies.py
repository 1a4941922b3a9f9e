"""One place for pins: ``pyproject.toml`` gives ranges, ``constraints.txt`` the exact
lock, and every third-party module the packages import (at the top or lazily inside a
feature) is declared."""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
import tomllib

from packaging.requirements import Requirement

from tests.conftest import REPO

PACKAGES = ("core", "schemas", "capture", "processing", "augmentation", "baselines",
            "benchmark", "forcekit")
PROVIDED_BY = {"pxr": "usd-core", "cv2": "opencv-contrib-python-headless",
               "open3d": "open3d-cpu", "skimage": "scikit-image", "PIL": "pillow",
               "yaml": "pyyaml", "psycopg": "psycopg", "sklearn": "scikit-learn"}
"""Import names whose distribution the installed metadata may not say (or says
ambiguously)."""


def _declared() -> dict[str, Requirement]:
    doc = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in doc["dependencies"]]
    for extra in doc["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return {_norm(r.name): r for r in reqs}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _locked() -> dict[str, str]:
    out = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if "==" in line:
            name, ver = line.split("==", 1)
            out[_norm(name.split("[")[0])] = ver.strip()
    return out


def _imports() -> dict[str, str]:
    """Top-level module name -> first file that imports it (every import statement,
    lazy ones inside functions included)."""
    found: dict[str, str] = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for n in names:
                    found.setdefault(n.split(".")[0], str(path.relative_to(REPO)))
    return found


def test_pyproject_gives_ranges_and_the_lock_satisfies_them():
    declared, locked = _declared(), _locked()
    exact = {n for n, r in declared.items() if any(s.operator == "==" for s in r.specifier)}
    assert exact == {"torch"}, f"exact pins belong in constraints.txt: {sorted(exact)}"
    for name, req in declared.items():
        assert name in locked, f"{name} is declared but not locked in constraints.txt"
        assert req.specifier.contains(locked[name], prereleases=True), \
            f"constraints.txt locks {name}=={locked[name]}, outside pyproject's {req.specifier}"


def test_every_runtime_import_is_declared():
    declared = _declared()
    dists = md.packages_distributions()
    first_party = set(PACKAGES)
    missing = []
    for mod, where in sorted(_imports().items()):
        if mod in first_party or mod in sys.stdlib_module_names or mod == "__future__":
            continue
        candidates = {_norm(PROVIDED_BY[mod])} if mod in PROVIDED_BY else {
            _norm(d) for d in dists.get(mod, ())}
        if not candidates & set(declared):
            missing.append(f"{mod} (imported in {where}; provided by "
                           f"{sorted(candidates) or 'nothing installed'})")
    assert not missing, "undeclared runtime imports: " + "; ".join(missing)
