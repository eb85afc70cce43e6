"""The disk cache's key: what a result depends on, and nothing else."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orbitlib.tools.cache import _code_fingerprint, cache_dir, cached_call, dependency_closure, is_cached, memory

ROOT = Path(__file__).resolve().parents[2]


def test_fingerprint_ignores_docstrings_and_comments_but_not_code():
    a = 'def f(x):\n    """Doc."""\n    return x + 1  # one\n'
    b = 'def f(x):\n    """Another doc, longer."""\n    # a comment\n    return x + 1\n'
    c = 'def f(x):\n    """Doc."""\n    return x + 2\n'
    assert _code_fingerprint(a) == _code_fingerprint(b)
    assert _code_fingerprint(a) != _code_fingerprint(c)


def test_dependency_closure_follows_imports_inside_functions_but_not_into_the_figures():
    tables = dependency_closure("orbitlib.paper.tables")
    assert "orbitlib.paper.figures" not in tables and "orbitlib.paper.style" not in tables
    assert {"orbitlib.control.collocation", "orbitlib.core.riccati", "orbitlib.paper.systems"} <= set(tables)
    assert "orbitlib.paper.registry" in tables  # imported inside write_tables
    assert "orbitlib.synthesis.lamination" not in tables
    assert "orbitlib.paper.tables" in dependency_closure("orbitlib.paper.figures")


_EDITS_AND_KEYS = """
import sys
from pathlib import Path
from orbitlib.tools import cache

def key(module):
    cache.code_version.cache_clear()
    cache.dependency_closure.cache_clear()
    return cache.code_version(module)

pkg = Path(sys.argv[1]) / "orbitlib"
base = key("orbitlib.paper.tables")
print(base)
print(key("orbitlib.paper.figures"))
figures = pkg / "paper" / "figures.py"
figures.write_text(figures.read_text().replace("color=OKABE_ITO[0], lw=2.5", 'color="red", lw=2.5')
                   + "\\n\\ndef _new_helper():\\n    return 1\\n")
print(key("orbitlib.paper.tables"))
print(key("orbitlib.paper.figures"))
colloc = pkg / "control" / "collocation.py"
colloc.write_text(colloc.read_text().replace('\"\"\"Direct collocation', '\"\"\"Edited prose. Direct collocation', 1))
print(key("orbitlib.paper.tables"))
colloc.write_text(colloc.read_text().replace("tol: float = 1e-9", "tol: float = 1e-8", 1))
print(key("orbitlib.paper.tables"))
"""


def test_a_table_rows_key_ignores_the_figures_and_prose_but_not_the_collocation_code(tmp_path):
    """In a copy of the package: a plot colour and a new helper in the figures module, then prose in the collocation
    module, leave a table row's key alone; a change to the collocation code changes it (one process edits and asks)."""
    shutil.copytree(ROOT / "orbitlib", tmp_path / "orbitlib", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    (tmp_path / "keys.py").write_text(_EDITS_AND_KEYS)
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    out = subprocess.run([sys.executable, str(tmp_path / "keys.py"), str(tmp_path)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    tables, figures, tables_after_plot, figures_after_plot, tables_after_prose, tables_after_code = \
        out.stdout.split()
    colloc = (tmp_path / "orbitlib" / "control" / "collocation.py").read_text()
    assert (tmp_path / "orbitlib" / "paper" / "figures.py").read_text().count('color="red"') == 1  # edits applied
    assert colloc.startswith('"""Edited prose.') and "tol: float = 1e-8" in colloc
    assert tables_after_plot == tables and figures_after_plot != figures
    assert tables_after_prose == tables
    assert tables_after_code != tables


@pytest.mark.parametrize("value, expect", [("off", None), ("0", None)])
def test_cache_can_be_switched_off(monkeypatch, value, expect):
    monkeypatch.setenv("ORBITLIB_CACHE", value)
    assert cache_dir() is expect


def test_cache_lives_outside_the_package(monkeypatch, tmp_path):
    monkeypatch.delenv("ORBITLIB_CACHE", raising=False)
    d = cache_dir()
    assert ROOT / "orbitlib" not in d.parents and d == ROOT / ".cache" / "orbitlib"
    monkeypatch.setenv("ORBITLIB_CACHE", str(tmp_path / "elsewhere"))
    assert cache_dir() == tmp_path / "elsewhere"


def test_the_top_level_package_depends_on_the_generic_layers_only():
    top = dependency_closure("orbitlib")
    assert "orbitlib.core.riccati" in top and "orbitlib.synthesis.lamination" in top
    assert not [m for m in top if m.startswith("orbitlib.paper")]


_SLOW = '''
import sys, time
from pathlib import Path
from orbitlib.tools.cache import cached_call

def slow(x, log, version):
    with open(log, "a") as fh:
        fh.write("computed\\n")
    time.sleep(1.5)
    return x * 2

if __name__ == "__main__":
    print(cached_call(slow, 21, sys.argv[1], "v1"))
'''


def test_concurrent_callers_compute_a_result_once(tmp_path):
    """Two processes asking for the same uncached result at the same time: one computes, the other waits and loads."""
    (tmp_path / "slowmod.py").write_text(_SLOW)
    log = tmp_path / "log.txt"
    env = {**os.environ, "ORBITLIB_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", f"import runpy, sys; sys.argv = ['slowmod', {str(log)!r}]; "
                               "runpy.run_module('slowmod', run_name='__main__')"],
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert outs == ["42", "42"]
    assert log.read_text().count("computed") == 1


def _twice(x, version):
    return 2 * x


def test_is_cached_tells_a_stored_call_from_a_new_one(monkeypatch, tmp_path):
    """What callers use to load stored results in process instead of starting workers for them."""
    monkeypatch.setenv("ORBITLIB_CACHE", str(tmp_path / "cache"))
    memory.cache_clear()
    try:
        assert not is_cached(_twice, 3, "v1")
        assert cached_call(_twice, 3, "v1") == 6
        assert is_cached(_twice, 3, "v1")
        assert not is_cached(_twice, 3, "v2") and not is_cached(_twice, 4, "v1")  # another key, another result
        monkeypatch.setenv("ORBITLIB_CACHE", "off")
        memory.cache_clear()
        assert not is_cached(_twice, 3, "v1")  # caching off: nothing is ever stored
    finally:
        memory.cache_clear()  # the next caller builds the memory of the restored environment
