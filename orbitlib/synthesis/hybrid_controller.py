"""The nonlinear feedback across impacts as a deployable controller: C code that takes the measured state ``z`` of a
hybrid system (a walker) and returns Theorem 3's input (the hybrid counterpart of :mod:`orbitlib.synthesis.controller`).

:func:`export_hybrid_controller` writes, for the series of :func:`~orbitlib.synthesis.hybrid_series.solve_hybrid_series`,
C that goes the whole way, ``u = feedback(z)``:

1. **the phase, decided across the impact.** ``s`` is the root of ``gamma'(s)^T (z - gamma(s)) = 0`` on the flight
   continued past both ends, ``[a, b] = [-margin T, (1 + margin) T]``, by Newton from the nearest of 512 equally
   spaced points of the orbit (:meth:`~orbitlib.synthesis.hybrid_series.HybridSeriesSolution.phase`, the same
   algorithm). It is decided afresh at every call: a state just before the impact has a phase near ``T`` (beyond it
   if it strikes late), its reset one near ``0`` (below it if it lands early), and the controller needs no signal
   of the impact and keeps no phase between calls;
2. ``xa = Z(s)^T (z - gamma(s))`` in Hale's frame (eq. (3) [def_trafo_Hale]), and the coordinates' domain
   ``det Dpsi(x) / det Dpsi(s, 0) > 0.05``;
3. the series feedback ``u = -1/2 R^-1 g(z)^T Dpsi(x)^-T dV/dx`` (Theorem 3), with its relative HJE residual
   ``|H(x, dV/dx)| / l(x, u)`` (eq. (6) [HJE_newCordinate]) as the trust criterion; where it exceeds ``trust`` the
   C returns the clipped linear feedback ``-K(s) xa`` of the hybrid Riccati solution if the caller asks for it,
   else 0 (the status codes of :data:`~orbitlib.synthesis.controller.STATUS`).

**Tables.** The series' functions of the phase are global Chebyshev interpolants of degree ~400 (the flight's
coefficients, :mod:`orbitlib.core.chebyshev`): evaluated as they are, one call would cost ~50 000 multiplications.
The export re-expands them piecewise, 24 Chebyshev coefficients on each of ``L`` equal pieces of ``[a, b]``, ``L``
doubled from 8 until every tabled function (``gamma``, ``gamma'``, ``gamma''``, ``Z``, ``V``'s coefficients and
their phase derivatives, ``K``) reproduces the global interpolant to ``1e-12`` of its largest value at seeded
points between the pieces' nodes. ``f(z)``, ``g(z)``, Hale's ``Dpsi(x) = [f(gamma) + Z' xa, Z]`` (the frame's
transport from the model) and the guard are CasADi-generated (``<name>_model.c``); the rest is the hand-written
generic C of ``orbitlib/synthesis/c/hybrid_controller.c``. No heap allocation, no static mutable data.

:func:`export_hybrid_controller` compiles what it wrote (gcc, ``-O2``) and checks it before returning: at states
around the whole continued flight (near both ends of ``[a, b]``, both sides of ``0`` and ``T``, on the tables'
piece ends) and at states on the guard and their resets, the phase and ``xa`` must match Python's to 1e-10, the
input to 1e-9 (the series' at every state, from a second build that trusts it everywhere, and the linear
fallback's where the exported build does not trust it; the trust decisions must agree) and the HJE residual to 1e-4 relative (a small difference of large terms, enough
for the trust decision); a state Python finds no phase for must be refused by the C too.
:func:`compile_hybrid_controller` loads it with ``ctypes`` (a :class:`CompiledHybridController`, whose
:meth:`~CompiledHybridController.feedback` drives :func:`~orbitlib.control.hybrid_loop.simulate_hybrid_feedback`).
"""

from __future__ import annotations

import ctypes
import numbers
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import casadi as ca
import numpy as np

from ..core.chebyshev import ChebyshevInterpolant, chebyshev_nodes
from ..core.hybrid_riccati import constant_weights
from ..errors import ControllerExportError, OrbitlibError, OutsideTubeError
from ..tools.codegen import build_shared_library
from .controller import (MIN_DOMAIN, STATUS, TRUST, bind_symbols, c_array, check_c_name, controller_state,
                         plant_call, render_template)
from .hybrid_series import PHASE_MAX_ITER, PHASE_TOL, HybridSeriesSolution, hale_jacobian
from .series import ON_ORBIT

__all__ = ["ExportedHybridController", "export_hybrid_controller", "HybridControllerOutput",
           "CompiledHybridController", "compile_hybrid_controller", "PIECE_COEFFICIENTS", "TABLE_RTOL"]

#: Chebyshev coefficients per piece of the tables.
PIECE_COEFFICIENTS = 24
#: Every tabled function must reproduce the series' interpolant to this fraction of its largest value.
TABLE_RTOL = 1e-12
#: The most pieces a table may use.
MAX_PIECES = 1024
_TABLES = frozenset({"cheb", "scan_t", "scan_z", "R", "RINV", "Q", "V_exp"})
_GENERATED = ("", "_state", "_init", "_plant", "_model", "_terms", "_guard")
_TEMPLATES = ("hybrid_controller.h", "hybrid_controller.c")


@dataclass(frozen=True)
class ExportedHybridController:
    """The files :func:`export_hybrid_controller` wrote, and what it measured on them.

    Attributes
    ----------
    name : str
        The C function's name (and the files' base name).
    directory : Path
        Where the files are.
    files : tuple of Path
        ``<name>.h``, ``<name>.c``, ``<name>_data.h``, ``<name>_model.c``, ``<name>_model.h``.
    n, m : int
        State and input dimensions.
    degree : int
        The series' degree.
    period : float
        The gait's period ``T``.
    interval : tuple of float
        ``(a, b)``, the phases the tables cover (the flight continued).
    pieces : int
        Chebyshev pieces of the tables (each of :data:`PIECE_COEFFICIENTS` coefficients).
    table_error : float
        The tables' largest error relative to each function's largest value (at most :data:`TABLE_RTOL`).
    derivative_error : float
        The largest difference of the tabled derivatives (``gamma'``, ``gamma''``, the coefficients' ``d/ds``: the
        pieces' own) from the interpolants' derivatives, relative to each one's largest value: the interpolants'
        rounding noise, amplified by differentiation (reported, not bounded).
    trust : float
        The largest trusted relative HJE residual.
    check : dict or None
        The compiled check: the states, how many the series was trusted at, compared with the fallback at and refused
        by both at (the series' input is compared at every state with a phase);
        the largest phase, coordinate, input, fallback and residual errors; the phases of the states on the guard and
        of their resets (None if ``check=False``).
    """

    name: str
    directory: Path
    files: tuple
    n: int
    m: int
    degree: int
    period: float
    interval: tuple
    pieces: int
    table_error: float
    derivative_error: float
    trust: float
    check: dict | None = None

    @property
    def sources(self) -> tuple[Path, Path]:
        """The C files a control loop compiles, ``<name>.c`` and ``<name>_model.c``."""
        return self.directory / f"{self.name}.c", self.directory / f"{self.name}_model.c"

    def as_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
            The name, dimensions, degree, period, interval, tables, trust, check and file paths.
        """
        return {"name": self.name, "input": "z, the plant's state (the phase is decided across the impact)",
                "n": self.n, "m": self.m, "method": "series across impacts", "degree": self.degree,
                "period": self.period, "interval": list(self.interval), "pieces": self.pieces,
                "coefficients_per_piece": PIECE_COEFFICIENTS, "table_error": self.table_error,
                "derivative_error": self.derivative_error, "trust": self.trust,
                "check": self.check, "files": [str(p) for p in self.files],
                "build": f"gcc -O2 -c {self.name}.c {self.name}_model.c"}


# ------------------------------------------------------------------------------------------------------------------
# tables
# ------------------------------------------------------------------------------------------------------------------
def _kept(series: HybridSeriesSolution) -> np.ndarray:
    """The basis indices of degrees ``2..d`` (degrees 0 and 1 of ``V`` are 0)."""
    return np.flatnonzero(series.basis.degrees >= 2)


def _layout(series: HybridSeriesSolution) -> dict:
    """Offsets of the tabled components: ``gamma``, ``gamma'``, ``gamma''`` (``n`` each), ``Z`` (``n x k``,
    column-major), ``c``, ``c'`` (the kept coefficients), ``K`` (``m x k``, row-major)."""
    n, m, nb = series.n, series.riccati.transverse.orbit.system.m, _kept(series).size
    k = n - 1
    off = {"G": 0, "G1": n, "G2": 2 * n, "Z": 3 * n, "C": 3 * n + n * k, "C1": 3 * n + n * k + nb}
    off["KG"] = off["C1"] + nb
    off["LEN"] = off["KG"] + m * k
    return off


def _values(series: HybridSeriesSolution, s: np.ndarray) -> np.ndarray:
    """The tabled functions themselves at the phases ``s``: ``gamma``, ``Z`` (column-major), ``V``'s kept
    coefficients and ``K`` (row-major), shape ``(len(s), n + n k + nb + m k)``."""
    s = np.asarray(s, dtype=float)
    tr = series.riccati.transverse
    flow = tr.orbit.system.flow
    n, m, k, N = series.n, flow.m, series.n - 1, len(s)
    gamma, Z, c, P = series.gamma(s), series.frames(s), series.coefficients(s), series.quadratic(s)
    # the mapped call stacks the n x m blocks side by side: column s m + j is g(gamma(s))[:, j]
    g = np.array(flow.functions[1].map(N)(ca.DM(gamma.T)), dtype=float).reshape(n, m, N, order="F")
    g = g.transpose(0, 2, 1)  # (n, N, m)
    B = np.einsum("sik,isj->sjk", Z, g).transpose(0, 2, 1)  # (N, k, m): Z^T g(gamma)
    K = 0.5 * np.einsum("ij,skj,skl->sil", np.linalg.inv(tr.cost.R_array()), B, P)
    return np.concatenate([gamma, Z.transpose(0, 2, 1).reshape(N, -1), c[:, _kept(series)], K.reshape(N, -1)], axis=1)


def _components(series: HybridSeriesSolution, s: np.ndarray) -> np.ndarray:
    """The tabled components at the phases ``s`` (:func:`_layout`) from the series' interpolants (their derivatives
    by the interpolants' own), shape ``(len(s), LEN)``."""
    n, keep = series.n, _kept(series)
    v = _values(series, s)
    nz = n * (n - 1)
    return np.concatenate([v[:, :n], series.gamma(s, 1), series.gamma(s, 2), v[:, n:n + nz], v[:, n + nz:n + nz + keep.size],
                           series.coefficients(s, derivative=1)[:, keep], v[:, n + nz + keep.size:]], axis=1)


def _group_scales(series: HybridSeriesSolution, values: np.ndarray) -> np.ndarray:
    """Per component, the largest absolute value of its group (``gamma``, ``gamma'``, ... of :func:`_layout`)."""
    off = _layout(series)
    bounds = [off[k] for k in ("G", "G1", "G2", "Z", "C", "C1", "KG", "LEN")]
    scale = np.empty(values.shape[1])
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        scale[lo:hi] = max(float(np.abs(values[:, lo:hi]).max()), 1e-300)
    return scale


def _value_scales(series: HybridSeriesSolution, values: np.ndarray) -> np.ndarray:
    """Per column of :func:`_values`, the largest absolute value of its group (``gamma``, ``Z``, ``V``'s coefficients,
    ``K``)."""
    n, nb = series.n, _kept(series).size
    bounds = [0, n, n * n, n * n + nb, values.shape[1]]
    scale = np.empty(values.shape[1])
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        scale[lo:hi] = max(float(np.abs(values[:, lo:hi]).max()), 1e-300)
    return scale


def _with_derivatives(series: HybridSeriesSolution, table: np.ndarray, width: float) -> np.ndarray:
    """The table of :func:`_layout` from that of :func:`_values`: ``gamma'``, ``gamma''`` and the coefficients' phase
    derivatives are the exact derivatives of the pieces' polynomials (``chebder``, padded)."""
    n, nb = series.n, _kept(series).size
    nz = n * (n - 1)
    P = table.shape[1]

    def der(block, times):
        d = np.polynomial.chebyshev.chebder(block, m=times, axis=1) * (2.0 / width) ** times
        return np.concatenate([d, np.zeros((d.shape[0], P - d.shape[1], d.shape[2]))], axis=1)

    g, Z, c, K = (table[:, :, :n], table[:, :, n:n + nz], table[:, :, n + nz:n + nz + nb],
                  table[:, :, n + nz + nb:])
    return np.concatenate([g, der(g, 1), der(g, 2), Z, c, der(c, 1), K], axis=2)


def _piecewise_tables(series: HybridSeriesSolution) -> tuple[np.ndarray, int, float, float]:
    """``(coefficients (L, PIECE_COEFFICIENTS, LEN), L, error, derivative error)``: the pieces doubled from 8 until the
    tabled functions reproduce the interpolants to :data:`TABLE_RTOL` (module text; their derivatives are the pieces'
    own, and their difference from the interpolants' derivatives is reported), or
    :class:`~orbitlib.errors.ControllerExportError`."""
    a, b = series.interval
    rng = np.random.default_rng(2026)
    pieces, error = 8, np.inf
    while pieces <= MAX_PIECES:
        edges = np.linspace(a, b, pieces + 1)
        nodes = np.concatenate([chebyshev_nodes(lo, hi, PIECE_COEFFICIENTS) for lo, hi in zip(edges[:-1], edges[1:])])
        values = _values(series, nodes).reshape(pieces, PIECE_COEFFICIENTS, -1)
        table = np.stack([ChebyshevInterpolant.from_samples(values[i], edges[i], edges[i + 1]).coeffs
                          for i in range(pieces)])
        probe = np.sort(rng.uniform(a, b, 6 * pieces))
        reference = _values(series, probe)
        error = float(np.max(np.abs(_evaluate(table, a, b, probe) - reference) / _value_scales(series, reference)))
        if error <= TABLE_RTOL:
            full = _with_derivatives(series, table, (b - a) / pieces)
            reference = _components(series, probe)
            derivative = float(np.max(np.abs(_evaluate(full, a, b, probe) - reference) /
                                      _group_scales(series, reference)))
            return full, pieces, error, derivative
        pieces *= 2
    raise ControllerExportError(f"the controller's tables do not reproduce the series with {MAX_PIECES} pieces of "
                                f"{PIECE_COEFFICIENTS} Chebyshev coefficients (relative error {error:.2e} > "
                                f"{TABLE_RTOL:g}): the series' interpolants are not resolved enough to table")


def _evaluate(table: np.ndarray, a: float, b: float, s: np.ndarray) -> np.ndarray:
    """The piecewise tables at the phases ``s`` (as the C's ``tables_at`` evaluates them)."""
    pieces = table.shape[0]
    t = (np.asarray(s, dtype=float) - a) / ((b - a) / pieces)
    i = np.clip(np.floor(t).astype(int), 0, pieces - 1)
    x = 2.0 * (t - i) - 1.0
    T = np.polynomial.chebyshev.chebvander(x, table.shape[1] - 1)  # (N, P)
    return np.einsum("np,npc->nc", T, table[i])


def _model_code(series: HybridSeriesSolution, directory: Path, name: str) -> dict:
    """``<name>_model.c/.h``: CasADi C of ``z -> (f, g)``, ``(z, gamma, Z, xa) -> (f, g, Dpsi(x), Dpsi(s, 0))`` and
    ``z -> guard(z)``; their work sizes."""
    system = series.riccati.transverse.orbit.system
    flow = system.flow
    n, k = flow.n, flow.n - 1
    f_fn, g_fn = flow.functions
    z, gamma, Zv, xa = ca.SX.sym("z", n), ca.SX.sym("gamma", n), ca.SX.sym("Z", n * k), ca.SX.sym("xa", k)
    Z = ca.reshape(Zv, n, k)
    fz, gz = ca.densify(f_fn(z)), ca.densify(g_fn(z))
    D = hale_jacobian(flow, gamma, Z, xa)
    D0 = ca.horzcat(f_fn(gamma), Z)
    functions = {"MODEL": ca.Function(f"{name}_model", [z], [fz, gz], ["z"], ["f", "g"]),
                 "TERMS": ca.Function(f"{name}_terms", [z, gamma, Zv, xa], [fz, gz, ca.densify(D), ca.densify(D0)],
                                      ["z", "gamma", "Z", "xa"], ["f", "g", "Dpsi", "Dpsi0"]),
                 "GUARD": ca.Function(f"{name}_guard", [z], [ca.densify(system.functions[0](z))], ["z"], ["guard"])}
    cg = ca.CodeGenerator(f"{name}_model.c", {"with_header": True})
    for fn in functions.values():
        cg.add(fn)
    cg.generate(str(directory) + "/")
    sizes = {f"ORB_{key}_SZ_{s.upper()}": getattr(fn, f"sz_{s}")() for key, fn in functions.items()
             for s in ("arg", "res", "iw", "w")}
    return {**sizes, **{f"ORB_{key}": fn.name() for key, fn in functions.items()}}


def _data_header(series: HybridSeriesSolution, table: np.ndarray, trust: float, sizes: dict, name: str) -> str:
    """``<name>_data.h``: the macros and tables of the controller."""
    tr = series.riccati.transverse
    n, m = series.n, tr.orbit.system.m
    Q, R = constant_weights(tr.cost, n - 1, m)
    a, b = series.interval
    off = _layout(series)
    scan_t, scan_z = series.scan
    keep = _kept(series)
    macros = {"ORB_N": n, "ORB_M": m, "ORB_K": n - 1, "ORB_NB": keep.size, "ORB_DEGREE": series.degree,
              "ORB_A": repr(float(a)), "ORB_B": repr(float(b)), "ORB_PIECES": table.shape[0],
              "ORB_WIDTH": repr(float((b - a) / table.shape[0])), "ORB_P": table.shape[1], "ORB_SCAN": len(scan_t),
              "ORB_TOL": repr(PHASE_TOL), "ORB_MAX_ITER": PHASE_MAX_ITER, "ORB_MIN_DOMAIN": repr(MIN_DOMAIN),
              "ORB_ON_ORBIT": repr(ON_ORBIT), "ORB_TRUST": repr(float(trust)),
              **{f"ORB_{k}": v for k, v in off.items()}, **sizes}
    body = [c_array("cheb", table), c_array("scan_t", scan_t), c_array("scan_z", scan_z), c_array("R", R),
            c_array("RINV", np.linalg.inv(R)), c_array("Q", Q),
            c_array("V_exp", series.basis.exponents[keep], "unsigned char")]
    head = (f"/* {name}_data.h: the tables of {name}.c (generated by orbitlib.synthesis.hybrid_controller; do not "
            "edit).\n * cheb: ORB_PIECES pieces of [ORB_A, ORB_B], each ORB_P Chebyshev coefficients (rows) of ORB_LEN "
            "components\n * (gamma, gamma', gamma'', Z column-major, V's coefficients and their phase derivatives, K "
            "row-major, at the\n * offsets ORB_G ... ORB_KG); scan_t, scan_z: the orbit at ORB_SCAN equally spaced "
            "phases; V_exp: the\n * exponents of the monomials xa^alpha of V's coefficients. */\n"
            f"#ifndef {name.upper()}_DATA_H\n#define {name.upper()}_DATA_H\n\n")
    return head + "".join(f"#define {k} {v}\n" for k, v in macros.items()) + "\n" + "\n".join(body) + "\n#endif\n"


def _matrix_text(M: np.ndarray) -> str:
    return "[" + "; ".join(" ".join(f"{v:.6g}" for v in row) for row in np.atleast_2d(M)) + "]"


# ------------------------------------------------------------------------------------------------------------------
# export
# ------------------------------------------------------------------------------------------------------------------
def export_hybrid_controller(directory, series: HybridSeriesSolution, *, name: str = "hybrid_controller",
                             trust: float = TRUST, check: bool = True, compiler: str | None = None,
                             description: str = "") -> ExportedHybridController:
    """Write the C controller ``u = feedback(z)`` of the series feedback across impacts (module text) and check it.

    Parameters
    ----------
    directory : path-like
        Created if missing; the five files are written there (see :attr:`ExportedHybridController.files`).
    series : HybridSeriesSolution
        The series of the HJE on the hybrid orbit (:func:`~orbitlib.synthesis.hybrid_series.solve_hybrid_series`).
    name : str, optional
        The C function's name and the files' base name (a C identifier).
    trust : float, optional
        The largest relative HJE residual ``|H| / l`` at which the series is trusted (default 0.1).
    check : bool, optional
        Compile the files (gcc, ``-O2``) and compare them with Python at check states before returning.
    compiler : str, optional
        The C compiler of the check (default ``gcc``).
    description : str, optional
        One line for the header (the system and the weights).

    Returns
    -------
    ExportedHybridController
        The files, the tables' size and error and the check's errors.

    Raises
    ------
    ControllerExportError
        The inputs do not fit (no :class:`~orbitlib.synthesis.hybrid_series.HybridSeriesSolution`, a bad name or
        trust), the tables do not resolve the series, or the compiled C disagrees with Python at the check states.
    CompilationError
        ``check`` is set but the C does not compile (or there is no compiler: pass ``check=False`` to write the files
        unchecked).
    """
    if not isinstance(series, HybridSeriesSolution):
        raise ControllerExportError(f"export_hybrid_controller needs the HybridSeriesSolution of solve_hybrid_series, "
                                    f"got {type(series).__name__}")
    check_c_name(name, _GENERATED, _TEMPLATES, _TABLES)
    if isinstance(trust, bool) or not (isinstance(trust, numbers.Real) and np.isfinite(trust) and trust > 0):
        raise ControllerExportError(f"trust must be a positive number (a relative HJE residual), got {trust!r}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    table, pieces, table_error, derivative_error = _piecewise_tables(series)
    sizes = _model_code(series, directory, name)
    (directory / f"{name}_data.h").write_text(_data_header(series, table, trust, sizes, name))
    tr = series.riccati.transverse
    n, m, T = series.n, tr.orbit.system.m, float(tr.orbit.period)
    Q, R = constant_weights(tr.cost, n - 1, m)
    a, b = series.interval
    values = {"NAME": name, "UNAME": name.upper(), "N": n, "M": m, "PERIOD": repr(T), "DEGREE": series.degree,
              "DESCRIPTION": description or f"{tr.orbit.system.name}: n = {n}, m = {m}", "A": f"{a:.6g}",
              "B": f"{b:.6g}", "MAX_ITER": PHASE_MAX_ITER, "SCAN": len(series.scan[0]), "TRUST": f"{trust:g}",
              "MIN_DOMAIN": f"{MIN_DOMAIN:g}", "Q": _matrix_text(Q), "R": _matrix_text(R)}
    for template, target in zip(_TEMPLATES, (f"{name}.h", f"{name}.c")):
        (directory / target).write_text(render_template(template, values))
    files = tuple(directory / f for f in (f"{name}.h", f"{name}.c", f"{name}_data.h", f"{name}_model.c",
                                          f"{name}_model.h"))
    exported = ExportedHybridController(name, directory, files, n, m, series.degree, T, (float(a), float(b)), pieces,
                                        table_error, derivative_error, float(trust))
    if not check:
        return exported
    return ExportedHybridController(**{**exported.__dict__, "check": _check_compiled(exported, series, compiler)})


def _check_phases(series: HybridSeriesSolution, pieces: int) -> np.ndarray:
    """Phases over the whole continued flight: near both ends of ``[a, b]``, both sides of ``0`` and ``T``, nine
    across the flight and three ends of the tables' pieces."""
    a, b = series.interval
    T = series.riccati.transverse.orbit.period
    edges = a + (b - a) * np.array([1, pieces // 2, pieces - 1]) / pieces
    return np.sort(np.r_[a + 1e-3 * (b - a), 0.5 * a, 0.0, np.linspace(0.0, T, 11)[1:-1], T, 0.5 * (T + b),
                         b - 1e-3 * (b - a), edges])


def _check_states(series: HybridSeriesSolution, pieces: int) -> np.ndarray:
    """States ``gamma(s) + Z(s) xa`` at :func:`_check_phases`, ``|xa|`` at 0.3 % and 1 % of the orbit's size, random
    directions (seeded)."""
    rng = np.random.default_rng(2026)
    size = float(np.abs(series.scan[1]).max())
    rows = []
    for s in _check_phases(series, pieces):
        for r in (0.003, 0.01):
            d = rng.normal(size=series.n - 1)
            rows.append(series.gamma(s) + series.frames(s) @ (r * size * d / np.linalg.norm(d)))
    return np.array(rows)


def _impact_states(series: HybridSeriesSolution) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(z-, reset(z-))`` for four distinct states on the guard (at :meth:`~HybridSeriesSolution.nonlinear_jump`'s
    impact phase; ``|xa-|`` from 0.5 % to 2 % of the orbit's size, random directions, seeded)."""
    rng = np.random.default_rng(7)
    system = series.riccati.transverse.orbit.system
    size = float(np.abs(series.scan[1]).max())
    pairs = []
    for r in (0.005, 0.01, 0.015, 0.02):
        d = rng.normal(size=series.n - 1)
        xa = r * size * d / np.linalg.norm(d)
        try:
            s_minus = series.nonlinear_jump(xa)[0]
        except OrbitlibError:
            continue
        z_minus = series.gamma(s_minus) + series.frames(s_minus) @ xa
        pairs.append((z_minus, system.reset_state(z_minus)))
    return pairs


def _reference(series: HybridSeriesSolution, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Python's ``x = (s, xa)``, the series' ``u``, the linear fallback's ``-K(s) xa`` and the relative HJE
    residual at ``z``."""
    s, xa = series.coordinates(z)
    H, ell = series.hje_residual(s, xa)
    rel = 0.0 if np.abs(xa).max() <= ON_ORBIT else (abs(H) / ell if ell > 0 else (0.0 if H == 0 else np.inf))
    return np.r_[s, xa], series.input(z, s), -series.linear_gain(s) @ xa, rel


def _check_compiled(exported: ExportedHybridController, series: HybridSeriesSolution, compiler) -> dict:
    """Compile in a scratch folder as deployed (``-O2``) and compare with Python at the check states, at states on
    the guard and at their resets: the phase, ``xa``, the HJE residual, the trust decision, the linear fallback where
    the series is not trusted, and the series' input everywhere (a second build that trusts it everywhere); where
    Python finds no phase, the C must refuse the state too."""
    with tempfile.TemporaryDirectory(prefix="orbitlib-hybrid-controller-") as tmp:
        builds = []
        for trust in ("as exported", "INFINITY"):  # the second trusts the series everywhere: its u at every state
            folder = Path(tmp) / ("exported" if trust == "as exported" else "trusting")
            folder.mkdir()
            for p in exported.files:
                shutil.copy(p, folder)
            if trust != "as exported":
                data = folder / f"{exported.name}_data.h"
                data.write_text(data.read_text().replace(f"#define ORB_TRUST {float(exported.trust)!r}\n",
                                                         f"#define ORB_TRUST {trust}\n"))
            scratch = ExportedHybridController(**{**exported.__dict__, "directory": folder})
            builds.append(compile_hybrid_controller(scratch, flags=("-O2",), compiler=compiler))
    compiled, trusting = builds
    worst = {"phase": 0.0, "coordinates": 0.0, "input": 0.0, "fallback": 0.0, "hje_residual": 0.0}
    impacts = _impact_states(series)
    states = [*_check_states(series, exported.pieces), *(z for pair in impacts for z in pair)]
    counts = {"trusted": 0, "fallback": 0, "refused": 0}
    fallback = compiled.new_state(fallback=True)
    for z in states:
        out, every = compiled(z, fallback), trusting(z)
        try:
            x_ref, u_ref, u_lin, rel_ref = _reference(series, z)
        except OutsideTubeError:
            if out.status != 2 or every.status != 2:
                raise ControllerExportError(f"the compiled hybrid controller returned status {out.status} at z = "
                                            f"{z.tolist()}, where Python finds no phase") from None
            counts["refused"] += 1
            continue
        if out.status not in (0, 1) or (out.status == 1) != (rel_ref > exported.trust) or every.status != 0:
            raise ControllerExportError(f"the compiled hybrid controller returned status {out.status} "
                                        f"({STATUS.get(out.status)}) at z = {z.tolist()} (x = {x_ref.tolist()}, "
                                        f"relative HJE residual {rel_ref:.3g} against trust {exported.trust:g})")
        worst["phase"] = max(worst["phase"], abs(out.x[0] - x_ref[0]) / exported.period)
        worst["coordinates"] = max(worst["coordinates"], _scaled(out.x[1:] - x_ref[1:], z))
        worst["input"] = max(worst["input"], _scaled(every.u - u_ref, u_ref))
        if out.status == 1:
            worst["fallback"] = max(worst["fallback"], _scaled(out.u - u_lin, u_lin))
        elif not np.array_equal(out.u, every.u):
            raise ControllerExportError(f"the compiled hybrid controller's two builds disagree at z = {z.tolist()}")
        counts["trusted" if out.status == 0 else "fallback"] += 1
        worst["hje_residual"] = max(worst["hje_residual"], abs(out.hje_residual - rel_ref) / max(1e-3, rel_ref))
    # the relative HJE residual is a small difference of large terms, and the tables' phase derivatives are the
    # pieces' own (they differ from the interpolants' by those's rounding noise, amplified): 1e-4 of it is what the
    # trust decision needs
    limits = {"phase": 1e-10, "coordinates": 1e-10, "input": 1e-9, "fallback": 1e-9, "hje_residual": 1e-4}
    bad = {k: v for k, v in worst.items() if not v <= limits[k]}
    if bad or counts["refused"] > len(states) // 2:
        raise ControllerExportError("the compiled hybrid controller does not reproduce the Python coordinates and "
                                    "feedback: " + (", ".join(f"{k} error {v:.2e} > {limits[k]:g}"
                                                              for k, v in bad.items()) or
                                                    f"{counts['refused']} of {len(states)} check states have no "
                                                    "phase"))
    across = [[float(compiled(zm).x[0]), float(compiled(zp).x[0])] for zm, zp in impacts]
    T = exported.period
    if not impacts or any(not (abs(sm - T) < 0.05 * T and abs(sp) < 0.05 * T) for sm, sp in across):
        raise ControllerExportError(f"the compiled hybrid controller does not decide the phase across the impact: "
                                    f"states on the guard and their resets got the phases {across} (expected near "
                                    f"T = {T:.6g} and near 0)")
    return {"states": len(states), "trusted": counts["trusted"], "compared_fallback": counts["fallback"],
            "refused_by_both": counts["refused"], "impact_pairs": len(impacts), "phases_across_impact": across,
            **{f"max_{k}_error": v for k, v in worst.items()}}


def _scaled(error: np.ndarray, reference: np.ndarray) -> float:
    """``max |error|`` relative to ``max(1, max |reference|)``."""
    return float(np.max(np.abs(error))) / max(1.0, float(np.max(np.abs(reference))))


# ------------------------------------------------------------------------------------------------------------------
# the compiled controller
# ------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HybridControllerOutput:
    """One call of the C controller across impacts.

    Attributes
    ----------
    u : numpy.ndarray
        The input, shape ``(m,)``.
    status : int
        0 ok, 1 series not trusted, 2 outside Hale's coordinates, 3 bad input
        (:data:`~orbitlib.synthesis.controller.STATUS`).
    x : numpy.ndarray
        The coordinates ``(s, xa)`` it found (NaN outside the coordinates).
    hje_residual : float
        The series' relative HJE residual at ``x``.
    iterations : int
        Newton steps on the foot-point condition.
    guard : float
        The guard function at ``z`` (positive between impacts).
    """

    u: np.ndarray
    status: int
    x: np.ndarray
    hje_residual: float
    iterations: int
    guard: float


def _state_type(n: int, m: int) -> type:
    class State(ctypes.Structure):
        _fields_ = [("fallback", ctypes.c_int), ("u_max", ctypes.c_double * m), ("x", ctypes.c_double * n),
                    ("guard", ctypes.c_double), ("hje_residual", ctypes.c_double),
                    ("newton_iterations", ctypes.c_int), ("status", ctypes.c_int)]
    return State


@dataclass(frozen=True)
class CompiledHybridController:
    """The exported hybrid controller compiled into a shared library and loaded with ``ctypes``.

    Made by :func:`compile_hybrid_controller`. ``compiled(z)`` calls ``<name>(state, z, u)``.

    Attributes
    ----------
    exported : ExportedHybridController
        What was compiled.
    library : Path
        The shared library.
    """

    exported: ExportedHybridController
    library: Path
    _lib: object = field(repr=False, compare=False)
    _state_type: type = field(repr=False, compare=False)

    def new_state(self, *, fallback: bool = False, u_max=None):
        """A fresh ``<name>_state``.

        Parameters
        ----------
        fallback : bool, optional
            Return the clipped linear feedback where the series is not trusted.
        u_max : array_like, optional
            Its bounds ``|u_i| <= u_max[i]``, one positive number or ``m`` of them (None: no bounds).

        Returns
        -------
        ctypes.Structure
            The state, initialised by ``<name>_init``.

        Raises
        ------
        InvalidSettingsError
            ``u_max`` does not have 1 or ``m`` positive entries.
        """
        return controller_state(self._lib, self.exported.name, self._state_type, self.exported.m, fallback=fallback,
                                u_max=u_max)

    def _vector(self, values, size: int, what: str) -> np.ndarray:
        v = np.ascontiguousarray(np.asarray(values, dtype=float).reshape(-1))
        if v.size != size:
            raise ControllerExportError(f"{self.exported.name}: {what} must have {size} entries, got {v.size}")
        return v

    def __call__(self, z, state=None) -> HybridControllerOutput:
        """``u = <name>(state, z)``.

        Parameters
        ----------
        z : array_like
            The plant's state, shape ``(n,)``.
        state : ctypes.Structure, optional
            The caller's state (its settings); None uses a fresh one.

        Returns
        -------
        HybridControllerOutput
            The input, the status and the diagnosis.

        Raises
        ------
        ControllerExportError
            ``z`` does not have ``n`` entries.
        """
        z = self._vector(z, self.exported.n, "z")
        state = self.new_state() if state is None else state
        u = np.zeros(self.exported.m)
        ptr = ctypes.POINTER(ctypes.c_double)
        status = getattr(self._lib, self.exported.name)(ctypes.byref(state), z.ctypes.data_as(ptr),
                                                        u.ctypes.data_as(ptr))
        return HybridControllerOutput(u, int(status), np.array(state.x[:]), float(state.hje_residual),
                                      int(state.newton_iterations), float(state.guard))

    def feedback(self, z) -> np.ndarray:
        """The input alone, as a feedback ``z -> u`` for :func:`~orbitlib.control.hybrid_loop.simulate_hybrid_feedback`.

        Parameters
        ----------
        z : array_like
            The plant's state, shape ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``u`` (the series' where trusted, 0 where not: no fallback).

        Raises
        ------
        OutsideTubeError
            The call found no coordinates (status 2 or 3).
        """
        out = self(z)
        if out.status >= 2:
            raise OutsideTubeError(f"the hybrid controller found no coordinates at z = "
                                   f"{np.array2string(np.asarray(z, dtype=float), precision=4)} (status {out.status}, "
                                   f"{STATUS[out.status]})")
        return out.u

    def plant(self, z, u) -> np.ndarray:
        """``z' = f(z) + g(z) u`` between impacts from the exported model (``<name>_plant``).

        Parameters
        ----------
        z : array_like
            The state, shape ``(n,)``.
        u : array_like
            The input, shape ``(m,)``.

        Returns
        -------
        numpy.ndarray
            ``z'``.

        Raises
        ------
        ControllerExportError
            ``z`` or ``u`` has the wrong size.
        """
        return plant_call(self._lib, self.exported.name, self._vector(z, self.exported.n, "z"),
                          self._vector(u, self.exported.m, "u"))


def compile_hybrid_controller(exported: ExportedHybridController, *, flags: Sequence[str] = ("-O2",),
                              compiler: str | None = None, timeout: float = 300.0) -> CompiledHybridController:
    """Compile ``<name>.c`` and ``<name>_model.c`` into a shared library and load it (``ctypes``).

    Parameters
    ----------
    exported : ExportedHybridController
        The files of :func:`export_hybrid_controller`.
    flags : sequence of str, optional
        Compiler flags (default ``-O2``, as deployed).
    compiler : str, optional
        The C compiler (default ``gcc``).
    timeout : float, optional
        Seconds the compiler may take.

    Returns
    -------
    CompiledHybridController
        The loaded controller.

    Raises
    ------
    ControllerExportError
        ``exported`` is not an :class:`ExportedHybridController`.
    CompilationError
        The compiler is missing or fails, or the library does not load.
    """
    if not isinstance(exported, ExportedHybridController):
        raise ControllerExportError(f"compile_hybrid_controller needs the ExportedHybridController of "
                                    f"export_hybrid_controller, got {type(exported).__name__}")
    name, d = exported.name, exported.directory
    library, lib = build_shared_library(d, exported.sources, name, compiler=compiler, flags=flags, timeout=timeout,
                                        caller="compile_hybrid_controller",
                                        depends=(d / f"{name}.h", d / f"{name}_data.h", d / f"{name}_model.h"))
    dbl = ctypes.POINTER(ctypes.c_double)
    State = _state_type(exported.n, exported.m)
    sp = ctypes.POINTER(State)
    bind_symbols(lib, library, {name: ([sp, dbl, dbl], ctypes.c_int), f"{name}_init": ([sp], None),
                                f"{name}_plant": ([dbl, dbl, dbl], None)}, "compile_hybrid_controller")
    return CompiledHybridController(exported, library, lib, State)
