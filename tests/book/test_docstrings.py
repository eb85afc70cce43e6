"""The public API of orbitlib has numpydoc docstrings, checked by numpydoc's own validator.

The public API is every function and class named in the ``__all__`` of an orbitlib module (``orbitlib.__main__``
aside), with the public methods of those classes and their properties (these need only a summary line). The
errors (subclasses of :class:`Exception`) document themselves by their one-line docstring and are not checked.
As in python-control's ``tests/docstrings_test.py``, :func:`numpydoc.validate.validate` is run on each object and a
chosen set of its error codes is enforced.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import pkgutil

import pytest
from numpydoc.docscrape import get_doc_object
from numpydoc.validate import validate

import orbitlib

#: numpydoc codes that fail the test (see numpydoc.validate.ERROR_MSGS).
CODES = {
    "GL08": "no docstring",
    "SS01": "no summary",
    "PR01": "parameters not documented",
    "PR02": "unknown parameters documented",
    "PR04": "parameter without a type",
    "PR07": "parameter without a description",
    "PR10": "no space before the colon of 'name : type'",
    "RT01": "no Returns section",
    "YD01": "no Yields section",
}
#: a class's constructor parameters are its fields, documented under Attributes rather than Parameters.
CLASS_SKIPS = {"PR01", "PR02", "PR04", "PR07"}
#: properties are documented by a summary line.
PROPERTY_CODES = {"GL08", "SS01"}


def _modules():
    names = ["orbitlib"] + sorted(m.name for m in pkgutil.walk_packages(orbitlib.__path__, "orbitlib.")
                                  if m.name.rsplit(".", 1)[-1] != "__main__")
    return [importlib.import_module(name) for name in names]


@functools.lru_cache(maxsize=None)
def public_api() -> tuple[tuple[str, str], ...]:
    """``(qualified name, kind)`` of every object of the public API; kind is function, class, method or property."""
    seen, out = set(), []
    for module in _modules():
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if inspect.isclass(obj) and issubclass(obj, BaseException):
                continue
            qual = f"{obj.__module__}.{obj.__qualname__}"
            if qual in seen:
                continue
            seen.add(qual)
            if inspect.isfunction(obj):
                out.append((qual, "function"))
                continue
            out.append((qual, "class"))
            for attr, value in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if inspect.isfunction(value) or isinstance(value, (classmethod, staticmethod)):
                    out.append((f"{qual}.{attr}", "method"))
                elif isinstance(value, (property, functools.cached_property)):
                    out.append((f"{qual}.{attr}", "property"))
    return tuple(out)


def _enforced(kind: str) -> set[str]:
    if kind == "property":
        return PROPERTY_CODES
    return set(CODES) - CLASS_SKIPS if kind == "class" else set(CODES)


def _violations(result: dict, codes: set[str]) -> list[str]:
    return [f"{code} ({message})" for code, message in result["errors"] if code in codes]


def test_public_api_is_collected():
    kinds = {kind for _, kind in public_api()}
    names = {name for name, _ in public_api()}
    assert kinds == {"function", "class", "method", "property"}
    assert len(names) > 250
    assert "orbitlib.core.riccati.solve_periodic_riccati" in names
    assert "orbitlib.core.riccati.PeriodicRiccatiSolution" in names
    assert not any(name.startswith("orbitlib.__main__") for name in names)


def test_public_api_docstrings_are_numpydoc():
    offenders = []
    for name, kind in public_api():
        problems = _violations(validate(name), _enforced(kind))
        if problems:
            offenders.append(f"{name} [{kind}]: " + "; ".join(problems))
    assert not offenders, (f"{len(offenders)} public objects of orbitlib break the numpydoc rules "
                           f"({', '.join(sorted(CODES))}):\n  " + "\n  ".join(offenders))


def _bad(x, y):
    """compute something.

    Parameters
    ----------
    x: float
        The first number.
    z : int
    """
    return x + y


def _good(x: float, y: int = 1) -> float:
    """Sum of two numbers.

    Parameters
    ----------
    x : float
        The first number.
    y : int, optional
        The second number.

    Returns
    -------
    float
        ``x + y``.
    """
    return x + y


def test_validator_catches_a_bad_docstring():
    bad = {code for code, _ in validate(get_doc_object(_bad))["errors"]}
    assert {"PR01", "PR02", "PR07", "PR10", "RT01"} <= bad
    assert not _violations(validate(get_doc_object(_good)), set(CODES))


def test_undocumented_function_is_caught():
    def undocumented(a):
        return a

    assert "GL08" in {code for code, _ in validate(get_doc_object(undocumented))["errors"]}


@pytest.mark.parametrize("kind, skipped", [("class", CLASS_SKIPS), ("property", set(CODES) - PROPERTY_CODES)])
def test_enforced_codes(kind, skipped):
    assert _enforced(kind) == set(CODES) - skipped


def test_the_api_reference_resolves_every_cross_reference(tmp_path):
    """The book's API page (its ``automodule`` blocks) built by Sphinx alone, with the book's autodoc, napoleon and
    nitpick settings and warnings as errors: a docstring that names an undocumented object (``:data:`X``` for an ``X``
    outside ``__all__``) fails here, in seconds, instead of at the end of ``make book``."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[2]
    blocks = re.findall(r"```\{eval-rst\}\n(.*?)```", (root / "book" / "api.md").read_text(), flags=re.S)
    assert sum(block.count(".. automodule::") for block in blocks) >= 20
    sphinx = yaml.safe_load((root / "book" / "_config.yml").read_text())["sphinx"]
    keys = ("autodoc_member_order", "autodoc_typehints", "autodoc_default_options", "napoleon_numpy_docstring",
            "napoleon_google_docstring")
    conf = {k: sphinx["config"][k] for k in keys}
    conf["nitpick_ignore_regex"] = [tuple(pair) for pair in sphinx["config"]["nitpick_ignore_regex"]]
    conf["extensions"] = [e for e in sphinx["extra_extensions"] if e.startswith("sphinx.ext.")]
    (tmp_path / "conf.py").write_text("nitpicky = True\n" + "".join(f"{k} = {v!r}\n" for k, v in conf.items()))
    (tmp_path / "index.rst").write_text("API\n===\n\n" + "\n".join(blocks))
    run = subprocess.run([sys.executable, "-m", "sphinx", "-b", "dummy", "-W", "--keep-going", "-q", str(tmp_path),
                          str(tmp_path / "_build")], capture_output=True, text=True, cwd=root, timeout=600)
    assert run.returncode == 0, run.stderr[-4000:]
