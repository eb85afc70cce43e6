"""compile_exported: the C of export_feedback compiled with gcc, loaded with ctypes, and equal to the CasADi Function."""

from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from orbitlib.errors import CompilationError, InvalidSettingsError
from orbitlib.tools.codegen import CompiledFeedback, compile_exported, export_feedback

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is on every machine of this project; skipped elsewhere")


def _function(scale: float = 1.0) -> ca.Function:
    """A small nonlinear ``u = k(x)``, 3 inputs and 2 outputs."""
    x = ca.SX.sym("x", 3)
    u = ca.vertcat(scale * ca.sin(x[0]) * x[1] + x[2] ** 3, ca.exp(-x[0] * x[2]) - ca.sqrt(1 + x[1] ** 2))
    return ca.Function("tiny", [x], [u], ["x"], ["u"])


def _casadi(fn: ca.Function, X: np.ndarray) -> np.ndarray:
    return np.vstack([np.array(fn(x)).ravel() for x in X])


@needs_gcc
def test_the_compiled_c_agrees_with_the_casadi_function(tmp_path):
    fn = _function()
    compiled = compile_exported(export_feedback(fn, tmp_path, name="tiny_feedback"))
    assert isinstance(compiled, CompiledFeedback)
    assert (compiled.name, compiled.n_in, compiled.n_out) == ("tiny_feedback", 3, 2)
    assert compiled.library.is_file() and compiled.library.parent == tmp_path
    X = np.random.default_rng(0).normal(size=(25, 3))
    U = compiled(X)
    assert U.shape == (25, 2)
    assert np.max(np.abs(U - _casadi(fn, X))) <= 1e-14 * np.max(np.abs(U))
    assert compiled(X[3]).shape == (2,) and np.array_equal(compiled(X[3]), U[3])


@needs_gcc
def test_the_library_works_after_its_folder_is_gone_and_a_new_export_is_not_shadowed(tmp_path):
    x = np.array([0.3, -0.7, 1.1])
    first = compile_exported(export_feedback(_function(1.0), tmp_path / "a", name="tiny"))
    shutil.rmtree(tmp_path / "a")
    assert np.allclose(first(x), _casadi(_function(1.0), [x])[0], rtol=1e-14, atol=0)
    # the same name and folder, another function: the loader must not hand back the first library
    second = compile_exported(export_feedback(_function(2.0), tmp_path / "a", name="tiny"))
    assert np.allclose(second(x), _casadi(_function(2.0), [x])[0], rtol=1e-14, atol=0)
    assert not np.allclose(second(x), first(x))


@needs_gcc
def test_a_state_of_the_wrong_length_is_refused(tmp_path):
    compiled = compile_exported(export_feedback(_function(), tmp_path, name="tiny"))
    with pytest.raises(InvalidSettingsError, match="length 3"):
        compiled(np.zeros(4))


@needs_gcc
def test_a_failing_compiler_raises_a_typed_error_with_its_message(tmp_path):
    exported = export_feedback(_function(), tmp_path, name="tiny")
    with pytest.raises(CompilationError, match=r"(?s)failed with status.*no_such_header_orbitlib"):
        compile_exported(exported, flags=("-include", "no_such_header_orbitlib.h"))


def test_a_missing_compiler_and_bad_arguments_raise_typed_errors(tmp_path):
    exported = export_feedback(_function(), tmp_path, name="tiny")
    with pytest.raises(CompilationError, match="no C compiler"):
        compile_exported(exported, compiler="no-such-compiler-orbitlib")
    with pytest.raises(InvalidSettingsError, match="timeout"):
        compile_exported(exported, timeout=0.0)
    with pytest.raises(InvalidSettingsError, match="ExportedFeedback"):
        compile_exported(tmp_path)
