"""The package's layout: the stages of the data flow as subpackages, a lower stage never importing
a higher one, no import circle (imports inside functions included). The contract is
`.importlinter` at the repository root, checked by import-linter on the package's import graph."""

from __future__ import annotations

import ast
import os
import pathlib
import subprocess
import sys

import pytest

import riplmi

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = pathlib.Path(riplmi.__file__).resolve().parent
#: the modules above every stage, which may use the public API of the package's root
TOP = ("riplmi.cli", "riplmi.pytest_plugin", "riplmi.__main__")


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        yield name, path


def test_the_import_contract_holds():
    exe = os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(exe):
        pytest.fail("lint-imports is not installed (the `test` extra of pyproject.toml installs import-linter)")
    p = subprocess.run([exe, "--no-cache", str(ROOT / ".importlinter")], capture_output=True, text=True,
                       cwd=PACKAGE.parent, timeout=300)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    assert "2 kept, 0 broken" in p.stdout


def test_the_stages_import_nothing_from_the_root_but_the_compiled_core():
    """The contract sets the root's own imports aside (it re-exports every stage); a stage that
    took the public API from the root would reach every stage through it, so none may."""
    bad = []
    for name, path in _modules():
        if name == "riplmi" or name.startswith(TOP):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module == "riplmi":
                bad += [f"{name}: from riplmi import {a.name}" for a in node.names if a.name != "_native"]
            elif isinstance(node, ast.ImportFrom) and node.level > 0:
                bad.append(f"{name}: a relative import (line {node.lineno})")
            elif isinstance(node, ast.Import):
                bad += [f"{name}: import {a.name}" for a in node.names if a.name == "riplmi"]
    assert not bad, "\n".join(bad)


def test_every_module_belongs_to_a_stage():
    stages = {"_util", "rig", "design", "loop", "review", "sweeps", "suite", "cli"}
    loose = [name for name, _ in _modules()
             if name.count(".") == 1 and name.split(".")[1] not in stages | {"__main__", "pytest_plugin"}]
    assert not loose, f"modules outside the stages: {loose}"


@pytest.mark.parametrize("old, new", [("controller", "riplmi.design.controller"), ("simulation", "riplmi.loop.simulation"),
                                      ("plant", "riplmi.rig.plant"), ("recording", "riplmi.review.recording"),
                                      ("swingup", "riplmi.loop.swingup"), ("dataset", "riplmi.sweeps.dataset")])
def test_an_old_import_path_gives_the_moved_module_with_a_deprecation_warning(old, new):
    """The paths earlier documentation used (``from riplmi.simulation import simulate``,
    ``riplmi.plant.load_rip``) still work, and say where the module is now."""
    import importlib
    import warnings

    moved = importlib.import_module(new)
    sys.modules.pop(f"riplmi.{old}", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert importlib.import_module(f"riplmi.{old}") is moved
        assert getattr(riplmi, old) is moved
    assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught)
