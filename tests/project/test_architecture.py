"""The package's layers hold: import-linter's contracts in pyproject.toml pass, and they would catch a violation."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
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


def _private_imports(package: Path) -> list[str]:
    """Every ``from <an orbitlib module> import _name`` in ``package`` (a name private to another module)."""
    import ast

    bad = []
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            inside = node.level > 0 or (node.module or "").split(".")[0] == "orbitlib"
            for alias in node.names if inside else ():
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    bad.append(f"{path.relative_to(package.parent)}:{node.lineno}: {node.module or '.'}.{alias.name}")
    return bad


def test_no_module_imports_a_name_private_to_another():
    """Helpers shared between modules have public names (``checked``, ``cvodes_integrator``, ...)."""
    bad = _private_imports(ROOT / "orbitlib")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_a_private_import_is_caught(tmp_path):
    pkg = tmp_path / "orbitlib"
    pkg.mkdir()
    (pkg / "a.py").write_text("from .b import _helper, public\nfrom __future__ import annotations\n")
    (pkg / "c.py").write_text("from orbitlib.b import _x as y\nfrom numpy import _pytesttester\n")
    assert [b.split(": ")[1] for b in _private_imports(pkg)] == ["b._helper", "orbitlib.b._x"]
