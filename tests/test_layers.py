"""The layers are a contract checked by import-linter (pyproject's [tool.importlinter]), not a
convention: the package keeps it, and the contract does catch an import that runs upward."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(cwd))
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_package_keeps_its_layer_contracts():
    run = _lint(ROOT)
    assert run.returncode == 0, run.stdout[-3000:]
    assert "2 kept, 0 broken" in run.stdout


def test_contract_catches_an_upward_import(tmp_path):
    """The same contracts on a copy in which the robot model imports the CLI: broken, and named."""
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    shutil.copytree(ROOT / "urdfcal", tmp_path / "urdfcal", ignore=shutil.ignore_patterns("__pycache__"))
    dh = tmp_path / "urdfcal" / "model" / "dh.py"
    dh.write_text(dh.read_text() + "\n\ndef _upward():\n    from ..cli import arguments  # noqa: F401\n")
    run = _lint(tmp_path)
    assert run.returncode != 0
    assert "urdfcal.model.dh -> urdfcal.cli.arguments" in run.stdout, run.stdout[-3000:]


def test_package_is_clean_under_ruff():
    run = subprocess.run([sys.executable, "-m", "ruff", "check", "urdfcal", "tests", "scripts"], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:]
