"""The package's layers hold: import-linter's contracts in pyproject.toml pass, and they would catch a violation."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(cwd))
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_layer_contracts_are_kept():
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "2 kept, 0 broken" in res.stdout


def test_a_core_module_importing_the_paper_layer_breaks_the_contract(tmp_path):
    shutil.copytree(ROOT / "orbitlib", tmp_path / "orbitlib", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    fourier = tmp_path / "orbitlib" / "core" / "fourier.py"
    fourier.write_text(fourier.read_text() + "\n\ndef _violation():\n    from ..paper import systems  # noqa\n")
    res = _lint(tmp_path)
    assert res.returncode != 0
    assert "orbitlib.core.fourier -> orbitlib.paper.systems" in res.stdout
