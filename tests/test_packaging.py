"""The install's shape: one import root, ``formation``; every package directory is installed.

pyproject's ``packages`` is a hand-written list: a package directory missing from it imports in the
checkout (tests pass) but is absent from a wheel. And the role folders (``agents/``, ``plant/``,
``leader/``, ``tools/``) are mapped under ``formation``, so none of these generic names may be
importable from outside the checkout.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# folder in the checkout -> its package name (pyproject's [tool.setuptools.package-dir])
FOLDERS = {"formation": "formation", "agents": "formation.agents", "plant": "formation.plant",
           "leader": "formation.leader", "tools": "formation.tools"}  # fmt: skip
GENERIC = ("tools", "plant", "agents", "leader")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def package_directories() -> set[str]:
    """The dotted names of every directory holding an ``__init__.py`` under the five folders."""
    names = set()
    for folder, package in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            if "__pycache__" in rel.parts:
                continue
            names.add(".".join((package, *rel.parts)))
    return names


def test_package_dir_maps_the_role_folders_under_formation():
    mapping = _pyproject()["tool"]["setuptools"]["package-dir"]
    assert mapping == {package: folder for folder, package in FOLDERS.items() if folder != "formation"}


def test_every_package_directory_is_listed_in_pyproject():
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    found = package_directories()
    assert "formation.tools.cli.commands" in found and "formation.plant.ros2" in found  # the walk sees nesting
    assert not found - listed, f"package directories missing from pyproject's packages: {sorted(found - listed)}"
    assert not listed - found, f"pyproject lists packages with no directory: {sorted(listed - found)}"


@pytest.mark.parametrize("name", GENERIC)
def test_generic_names_are_not_importable_outside_the_checkout(name, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", f"import {name}; print({name}.__file__)"],
        cwd=tmp_path,  # not the checkout: its folders would be on sys.path as the current directory
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0, f"`import {name}` works outside the checkout: {proc.stdout.strip()}"
    assert f"No module named '{name}'" in proc.stderr


def test_the_role_folders_import_under_formation_outside_the_checkout(tmp_path):
    """The same interpreter finds the roles as formation.* (so the failures above are not a broken install)."""
    code = "import formation.agents.agent, formation.plant.emulator, formation.leader.leader, formation.tools.cli.main"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
