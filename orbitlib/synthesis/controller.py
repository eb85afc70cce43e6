"""The orbital feedback as a deployable controller: C code that takes the measured state ``z`` (Theorem 3, in C).

:func:`~orbitlib.tools.codegen.export_feedback` writes the feedback ``u(x)`` of the transverse coordinates
``x = (x0, xa)``. A controller on a robot measures ``z``. :func:`export_controller` writes C that goes the whole way,
``u = feedback(z)``:

1. the phase ``x0`` of the nearest point ``gamma(x0)`` of the orbit, by Newton on the orthogonality condition
   ``gamma'(x0)^T (z - gamma(x0)) = 0`` (at most 30 steps), warm-started from the previous call's phase, with wrap-around
   to ``[0, T)``. A cold start scans the orbit first (as :meth:`~orbitlib.core.frame.MovingFrame.to_x` does: the
   deepest local minima of the distance, each refined, a nearest point that must be unique). It runs when there is no
   warm start, when Newton fails, and when ``z`` lies farther than the frame's tube radius from the orbit;
2. ``xa = Z(x0)^T (z - gamma(x0))`` in Hale's frame (eq. (3) [def_trafo_Hale]), polished by Newton on ``psi(x) = z``
   where the tabled frame leaves a residual, and the coordinates' domain ``det Dpsi(x) / det Dpsi(x0, 0) > 0.05``;
3. the feedback: the series ``u = -1/2 R^{-1} G(x)^T dV/dx`` (Theorem 3, :mod:`orbitlib.synthesis.series`) with
   ``G(x) = Dpsi(x)^{-1} g(z)``, or the linear PRE feedback ``u = -K(x0) xa`` (eq. (11) [p1Riccati]).

The valid region is reported, not guessed: a status code says where the coordinates are not defined, and where the
series is not trusted (its relative HJE residual ``|H(x, dV/dx)| / l(x, u)`` above ``trust``, the criterion of
:meth:`~orbitlib.synthesis.series.SeriesSolution.trusted_at`). There the C returns the saturated linear feedback if
the caller asks for it, else 0.

The C is hand-written and generic (``orbitlib/synthesis/c``, rendered with the system's dimensions and name): the
harmonics ``cos(k w x0), sin(k w x0)`` come from one ``sincos`` by angle addition, and the Fourier series are read
from tables (``<name>_data.h``). These are the same coefficients as the Python interpolants (trimmed where
the harmonics fall below 1e-15 of the largest), and the gain ``K(x0)`` is resampled until it is resolved to 1e-11.
Only the model ``f(z), g(z)`` and the weight ``Q(x0)`` are CasADi-generated (``<name>_model.c``). There is no heap
allocation and no static mutable data: the warm start lives in a caller-owned ``<name>_state``.

:func:`export_controller` compiles what it wrote (gcc, ``-O2``, as deployed) and checks it before returning. At states
on rings around the orbit, each cold and warm-started from the state before, the coordinates must match
:meth:`~orbitlib.core.frame.MovingFrame.to_x` to 1e-10, the input the Python feedback to 1e-9, and the HJE residual
:meth:`~orbitlib.synthesis.series.SeriesSolution.relative_hje_residual`. :func:`compile_controller` loads the C with
``ctypes`` (a :class:`CompiledController`), including the pure-C closed loop ``<name>_closed_loop_rk4`` of
``<name>_sim.c``.
"""

from __future__ import annotations

import ctypes
import functools
import numbers
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Sequence

import casadi as ca
import numpy as np

from ..core.fourier import PeriodicInterpolant, uniform_nodes
from ..core.frame import MovingFrame
from ..core.problem import OrbitalProblem
from ..core.riccati import PeriodicRiccatiSolution
from ..core.system import ControlSystem
from ..errors import CompilationError, ControllerExportError, IntegrationError, InvalidSettingsError, OutsideTubeError
from ..tools.codegen import build_shared_library
from .series import HJE_ROUNDING, ON_ORBIT, SeriesSolution

__all__ = ["STATUS", "ExportedController", "export_controller", "ControllerOutput", "ControllerLoop",
           "CompiledController", "compile_controller", "render_template", "c_array", "check_c_name",
           "controller_state", "plant_call", "bind_symbols"]

#: The status codes of the C controller (``<NAME>_OK`` ... in its header).
STATUS = {0: "ok", 1: "untrusted", 2: "outside tube", 3: "bad input"}
#: Largest relative HJE residual ``|H| / l`` at which the series is trusted (:meth:`SeriesSolution.trusted_at`).
TRUST = 0.1
#: Smallest ``det Dpsi(x) / det Dpsi(x0, 0)`` at which Hale's coordinates are used (:meth:`MovingFrame.to_x`).
MIN_DOMAIN = 0.05
#: Harmonics whose amplitudes all lie below this fraction of a series' largest coefficient are not tabled.
TRIM = 1e-15
#: The tabled gain ``K(x0)`` must reproduce ``riccati.gain`` between its samples to this fraction of ``max |K|``.
GAIN_RTOL = 1e-11
#: The most samples of ``K(x0)`` the gain table may use.
MAX_GAIN_SAMPLES = 16385
_NEWTON_TOL, _ACCEPT, _MAX_ITER, _BASINS, _POLISH = 1e-13, 1e-8, 30, 8, 3
#: The coordinates are returned only if ``|psi(x) - z| < _POLISH_TOL max(1, |z|)`` after the polish (else status 2).
_POLISH_TOL = 1e-10
#: The tables of ``<name>_data.h`` (file-scope names of the generated C).
_TABLES = frozenset({"gamma_a", "gamma_b", "gain_a", "gain_b", "scan_z", "R", "RINV", "Z_a", "Z_b", "V_a", "V_b",
                     "V_exp"})
_LANES, _BLOCK = 4, 8  # components per inner step of the C's Fourier sums; harmonics per block
_TEMPLATES = ("controller.h", "controller.c", "controller_sim.c")


@dataclass(frozen=True)
class ExportedController:
    """The files :func:`export_controller` wrote, and what it measured on them.

    Attributes
    ----------
    name : str
        The C function's name (and the files' base name).
    directory : Path
        Where the files are.
    files : tuple of Path
        ``<name>.h``, ``<name>.c``, ``<name>_data.h``, ``<name>_model.c``, ``<name>_model.h``, ``<name>_sim.c``.
    n, m : int
        State and input dimensions.
    method : str
        ``"series"`` or ``"linear"``.
    degree : int or None
        The series' degree (None for the linear feedback).
    period : float
        The orbit's period ``T`` (physical time).
    tube_radius : float
        Within ``|xa|`` below it the coordinates are certainly defined (no scan on a warm start).
    trust : float
        The largest trusted relative HJE residual.
    modes : dict
        Harmonics tabled per series (``gamma``, ``Z``, ``gain``, ``V``) and the gain's samples.
    check : dict or None
        The compiled check: states and calls (each state cold and warm-started), largest coordinate, input and
        residual errors (None if ``check=False``).
    """

    name: str
    directory: Path
    files: tuple
    n: int
    m: int
    method: str
    degree: int | None
    period: float
    tube_radius: float
    trust: float
    modes: dict = field(default_factory=dict)
    check: dict | None = None

    @property
    def sources(self) -> tuple[Path, Path]:
        """The C files a control loop compiles, ``<name>.c`` and ``<name>_model.c``."""
        return self.directory / f"{self.name}.c", self.directory / f"{self.name}_model.c"

    @property
    def sim_source(self) -> Path:
        """``<name>_sim.c``, the closed-loop RK4 for offline checks."""
        return self.directory / f"{self.name}_sim.c"

    def as_dict(self) -> dict:
        """JSON-ready summary.

        Returns
        -------
        dict
            The name, dimensions, method, degree, period, tube radius, trust, modes, check and file paths.
        """
        return {"name": self.name, "input": "z, the plant's state", "n": self.n, "m": self.m, "method": self.method,
                "degree": self.degree, "period": self.period, "tube_radius": self.tube_radius, "trust": self.trust,
                "modes": dict(self.modes), "check": self.check, "files": [str(p) for p in self.files],
                "build": f"gcc -O2 -c {self.name}.c {self.name}_model.c"}


# ------------------------------------------------------------------------------------------------------------------
# inputs and tables
# ------------------------------------------------------------------------------------------------------------------
def _check_inputs(frame, problem, riccati, series, name: str, trust: float) -> None:
    if not isinstance(frame, MovingFrame):
        raise ControllerExportError(f"export_controller needs Hale's moving frame (a MovingFrame from hale_frame(orbit)),"
                                    f" got {type(frame).__name__}: the C finds the phase from the frame's series")
    if not isinstance(problem, OrbitalProblem):
        raise ControllerExportError(f"problem must be an OrbitalProblem, got {type(problem).__name__}")
    if not isinstance(riccati, PeriodicRiccatiSolution) or riccati.lq.input_gain is None:
        raise ControllerExportError("riccati must be the PeriodicRiccatiSolution of the problem "
                                    "(solve_periodic_riccati(linearize(hamiltonian_system(problem)).periodic_lq()))")
    if series is not None and not isinstance(series, SeriesSolution):
        raise ControllerExportError(f"series must be a SeriesSolution (solve_series) or None, got "
                                    f"{type(series).__name__}")
    if series is not None and series.problem is not problem:
        raise ControllerExportError("series was solved for another problem than the one given")
    check_c_name(name, _GENERATED, _TEMPLATES, _TABLES)
    if isinstance(trust, bool) or not (isinstance(trust, numbers.Real) and np.isfinite(trust) and trust > 0):
        raise ControllerExportError(f"trust must be a positive number (a relative HJE residual), got {trust!r}")
    if problem.n != frame.n or abs(problem.period - frame.period) > 1e-12 * frame.period:
        raise ControllerExportError(f"the problem (n = {problem.n}, T = {problem.period:.12g}) is not posed on this "
                                    f"frame (n = {frame.n}, T = {frame.period:.12g})")
    if abs(riccati.period - problem.period) > 1e-12 * problem.period:
        raise ControllerExportError(f"riccati has period {riccati.period:.12g}, the problem {problem.period:.12g}")
    _check_same_coordinates(frame, problem)


#: The identifiers the export makes of the name (``<name>``, ``<name>_state``, ...).
_GENERATED = ("", "_state", "_init", "_coordinates", "_stage_cost", "_plant", "_closed_loop_rk4", "_model", "_weight")
_C_WORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long register "
    "restrict return short signed sizeof static struct switch typedef union unsigned void volatile while main "
    "acos asin atan atan2 cos sin tan cosh sinh tanh exp log log10 log2 pow sqrt cbrt hypot fabs fmod fmin fmax floor "
    "ceil round trunc isfinite isnan isinf nan memcpy memset memmove memcmp strlen".split())


@functools.cache
def _reserved_names(templates: tuple, tables: frozenset) -> frozenset:
    """Identifiers a controller's name must not take: C keywords, the libm and string functions, and the file-scope
    names of the templates and of the data header (its static functions, types and tables)."""
    folder = resources.files("orbitlib.synthesis").joinpath("c")
    code = "\n".join(folder.joinpath(t).read_text() for t in (*templates, "shared.inc"))
    own = re.findall(r"^static\s+[\w\s\*]*?\b(\w+)\s*\(", code, re.M) + re.findall(r"}\s*(\w+)\s*;", code)
    return _C_WORDS | frozenset(own) | tables


def check_c_name(name: str, generated: Sequence[str], templates: Sequence[str], tables: frozenset) -> None:
    """:class:`~orbitlib.errors.ControllerExportError` unless ``name`` is a C identifier that none of the names the
    export makes of it (``name + suffix`` for the suffixes ``generated``) collides with: a C keyword, a function of
    ``math.h`` or ``string.h``, a file-scope name of the ``templates`` (in ``orbitlib/synthesis/c``) or a table.

    Parameters
    ----------
    name : str
        The controller's name.
    generated : sequence of str
        The suffixes of the identifiers made of it (``""``, ``"_state"``, ...).
    templates : sequence of str
        The C templates it is rendered into.
    tables : frozenset
        The names of the data header's tables.

    Returns
    -------
    None
        The name is usable.

    Raises
    ------
    ControllerExportError
        It is not a C identifier, or one of its identifiers is taken.
    """
    if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,62}", name)):
        raise ControllerExportError(f"name must be a C identifier (a letter, then letters, digits, _), got {name!r}")
    taken = _reserved_names(tuple(templates), frozenset(tables))
    if any(name + suffix in taken for suffix in generated) or name.upper() == "ORB" \
            or name.upper().startswith("ORB_") or name.lower().startswith("casadi"):
        raise ControllerExportError(f"name {name!r} is taken in the generated C (a C keyword, a function of math.h or "
                                    "string.h, or a name of the controller's own code): choose another, e.g. "
                                    f"'{name}_controller'")


def _check_same_coordinates(frame: MovingFrame, problem: OrbitalProblem) -> None:
    """The problem's transverse model is the frame's: ``G(x) = Dpsi(x)^{-1} g(psi(x))`` at a few states."""
    system = frame.orbit.system
    rng = np.random.default_rng(7)
    for x0 in frame.period * np.array([0.1, 0.45, 0.8]):
        xa = 0.2 * frame.tube_radius * rng.normal(size=frame.n - 1) / np.sqrt(frame.n - 1)
        x = np.r_[x0, xa]
        z = frame.to_z(x)
        G = np.linalg.solve(frame.Dpsi(x), system.input_matrix(z).reshape(frame.n, -1))
        G_problem = problem.system.input_matrix(x).reshape(frame.n, -1)
        if np.max(np.abs(G - G_problem)) > 1e-8 * max(1.0, np.max(np.abs(G))):
            raise ControllerExportError("the problem's transverse system is not the system of this frame in Hale's "
                                        "coordinates (G(x) differs from Dpsi^-1 g(psi(x))); build it with "
                                        "transverse_system(orbit.system, frame)")


def _table(interp: PeriodicInterpolant) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` of a series, flattened per harmonic, trimmed and padded with zero components to a multiple of
    ``_LANES`` (the C reads four at a time); at least one harmonic (C has no empty arrays)."""
    ip = interp.trimmed(TRIM)
    a = ip.cos_coeffs.reshape(ip.cos_coeffs.shape[0], -1)
    b = ip.sin_coeffs.reshape(ip.sin_coeffs.shape[0], -1)
    if b.shape[0] == 0:
        a, b = np.vstack([a, np.zeros_like(a)]), np.zeros_like(a)
    pad = -a.shape[1] % _LANES
    return np.pad(a, ((0, 0), (0, pad))), np.pad(b, ((0, 0), (0, pad)))


def _blocks(modes: int) -> int:
    """The harmonics' array length in C: ``modes`` rounded up to whole blocks of ``_BLOCK``."""
    return _BLOCK * max(1, -(-modes // _BLOCK))


def _gain_table(riccati: PeriodicRiccatiSolution) -> tuple[PeriodicInterpolant, int, float]:
    """``K(x0) = input_gain(x0) P(x0)`` as a trigonometric series, samples doubled until it is resolved (GAIN_RTOL)."""
    T = riccati.period
    count = 65
    while True:
        t = uniform_nodes(T, count)
        K = riccati.gain(t)
        interp = PeriodicInterpolant.from_samples(K, T)
        mid = t + 0.5 * T / count
        err = float(np.max(np.abs(interp(mid) - riccati.gain(mid))))
        scale = max(float(np.max(np.abs(K))), 1e-300)
        if err <= GAIN_RTOL * scale:
            return interp, count, err / scale
        if 2 * count - 1 > MAX_GAIN_SAMPLES:
            raise ControllerExportError(f"the gain K(x0) is not resolved by {count} equally spaced samples (relative "
                                        f"error {err / scale:.2e} between them > {GAIN_RTOL:g}): its table would be "
                                        "too large for a controller")
        count = 2 * count - 1


def _array(name: str, values, ctype: str = "double") -> str:
    assert name in _TABLES, name  # the names a controller may not take (check_c_name)
    return c_array(name, values, ctype)


def _model_code(frame: MovingFrame, problem: OrbitalProblem, directory: Path, name: str) -> dict:
    """``<name>_model.c/.h``: CasADi C of ``z -> (f(z), g(z))`` and ``x0 -> Q(x0)``; their work sizes."""
    system = frame.orbit.system
    f_fn, g_fn = system.functions
    z = ca.SX.sym("z", system.n)
    x0 = ca.SX.sym("x0")
    model = ca.Function(f"{name}_model", [z], [ca.densify(f_fn(z)), ca.densify(g_fn(z))], ["z"], ["f", "g"])
    weight = ca.Function(f"{name}_weight", [x0], [ca.densify(problem.Q_expr(x0))], ["x0"], ["Q"])
    cg = ca.CodeGenerator(f"{name}_model.c", {"with_header": True})
    cg.add(model)
    cg.add(weight)
    cg.generate(str(directory) + "/")
    return {f"ORB_{key}_SZ_{s.upper()}": getattr(fn, f"sz_{s}")() for key, fn in (("MODEL", model), ("WEIGHT", weight))
            for s in ("arg", "res", "iw", "w")}


def _data_header(frame, problem, riccati, series, trust: float, sizes: dict, name: str) -> tuple[str, dict]:
    """``<name>_data.h``: the macros and tables of the controller; and the harmonics per table."""
    n, m, T = problem.n, problem.m, problem.period
    ga, gb = _table(frame.gamma)
    gain, samples, gain_err = _gain_table(riccati)
    Ka, Kb = _table(gain)
    modes = {"gamma": gb.shape[0], "gain": Kb.shape[0], "gain_samples": samples, "gain_table_error": gain_err}
    scan = min(8 * frame.gamma.modes + 64, 2048)
    macros = {"ORB_N": n, "ORB_M": m, "ORB_K": n - 1, "ORB_PERIOD": repr(float(T)),
              "ORB_OMEGA": repr(float(2.0 * np.pi / T)), "ORB_TOL": repr(_NEWTON_TOL), "ORB_ACCEPT": repr(_ACCEPT),
              "ORB_MAX_ITER": _MAX_ITER, "ORB_BLOCK": _BLOCK,
              "ORB_SCAN": scan, "ORB_BASINS": _BASINS, "ORB_POLISH": _POLISH, "ORB_POLISH_TOL": repr(_POLISH_TOL),
              "ORB_RHO": repr(float(frame.tube_radius)),
              "ORB_MIN_DOMAIN": repr(MIN_DOMAIN), "ORB_ON_ORBIT": repr(ON_ORBIT),
              "ORB_HJE_ROUNDING": repr(HJE_ROUNDING), "ORB_TRUST": repr(float(trust)), "ORB_SERIES": int(series is not None),
              "ORB_GAMMA_MODES": gb.shape[0], "ORB_GAMMA_LEN": gb.shape[1], "ORB_GAMMA_HARMONICS": _blocks(gb.shape[0]),
              "ORB_GAIN_MODES": Kb.shape[0], "ORB_GAIN_LEN": Kb.shape[1],
              "ORB_MODEL": f"{name}_model", "ORB_WEIGHT": f"{name}_weight", **sizes}
    body = [_array("gamma_a", ga), _array("gamma_b", gb), _array("gain_a", Ka), _array("gain_b", Kb),
            _array("scan_z", frame.gamma(uniform_nodes(T, scan))), _array("R", problem.R), _array("RINV", problem.R_inv)]
    used = [gb.shape[0], Kb.shape[0]]
    if n >= 3:
        Za, Zb = _table(frame.Z)
        body += [_array("Z_a", Za), _array("Z_b", Zb)]
        macros["ORB_Z_MODES"] = modes["Z"] = Zb.shape[0]
        macros["ORB_Z_LEN"] = Zb.shape[1]
        used.append(Zb.shape[0])
    if series is not None:
        ip = series.interpolant
        keep = np.flatnonzero(np.any(ip.cos_coeffs != 0, axis=0) | np.any(ip.sin_coeffs != 0, axis=0))
        Va, Vb = _table(PeriodicInterpolant(ip.period, ip.cos_coeffs[:, keep], ip.sin_coeffs[:, keep]))
        body += [_array("V_a", Va), _array("V_b", Vb), _array("V_exp", series.basis.exponents[keep], "unsigned char")]
        macros.update(ORB_V_MODES=Vb.shape[0], ORB_V_LEN=Vb.shape[1], ORB_NB=keep.size, ORB_DEGREE=series.degree)
        modes["V"] = Vb.shape[0]
        used.append(Vb.shape[0])
    if n == 2:
        macros["ORB_Z_LEN"] = _LANES  # the planar normal, in closed form from gamma
    macros["ORB_HMAX"] = max(used)
    macros["ORB_HARMONICS"] = _blocks(max(used))
    head = (f"/* {name}_data.h: the tables of {name}.c (generated by orbitlib.synthesis.controller; do not edit).\n"
            " * Fourier series a_0 + sum_k a_k cos(k w t) + b_k sin(k w t), w = 2 pi / T: *_a holds a_0..a_K and *_b\n"
            " * b_1..b_K, one row of components per harmonic; scan_z: gamma at ORB_SCAN equally spaced phases; V_exp: the\n"
            " * exponents of the monomials xa^alpha of the series' coefficients V_a, V_b. */\n"
            f"#ifndef {name.upper()}_DATA_H\n#define {name.upper()}_DATA_H\n\n")
    text = head + "".join(f"#define {k} {v}\n" for k, v in macros.items()) + "\n" + "\n".join(body) + "\n#endif\n"
    return text, modes


def render_template(template: str, values: dict) -> str:
    """The C template ``orbitlib/synthesis/c/<template>`` with its ``@KEY@`` placeholders filled from ``values`` and
    ``@SHARED@`` by the code the controllers share (``shared.inc``: linear algebra, the series' gradient).

    Parameters
    ----------
    template : str
        The template's file name.
    values : dict
        ``KEY -> value`` (written with ``str``).

    Returns
    -------
    str
        The C text.

    Raises
    ------
    ControllerExportError
        A placeholder is left unfilled.
    """
    folder = resources.files("orbitlib.synthesis").joinpath("c")
    text = folder.joinpath(template).read_text().replace("@SHARED@", folder.joinpath("shared.inc").read_text())
    for key, value in values.items():
        text = text.replace(f"@{key}@", str(value))
    left = sorted(set(re.findall(r"@[A-Z_]+@", text)))
    if left:
        raise ControllerExportError(f"internal: the template {template} has unfilled placeholders {left}")
    return text


def c_array(name: str, values, ctype: str = "double") -> str:
    """A ``static const`` C array of the flattened ``values``, six to a line (doubles exactly, by ``repr``).

    Parameters
    ----------
    name : str
        The array's name.
    values : array_like
        Its entries (flattened row-major).
    ctype : str, optional
        ``"double"`` or an integer type.

    Returns
    -------
    str
        The C definition.
    """
    flat = np.asarray(values).ravel()
    fmt = (lambda v: repr(float(v))) if ctype == "double" else (lambda v: str(int(v)))
    rows = [", ".join(fmt(v) for v in flat[i:i + 6]) for i in range(0, flat.size, 6)]
    return f"static const {ctype} {name}[{flat.size}] = {{\n  " + ",\n  ".join(rows) + "\n};\n"


def _matrix_text(M: np.ndarray) -> str:
    return "[" + "; ".join(" ".join(f"{v:.6g}" for v in row) for row in np.atleast_2d(M)) + "]"


# ------------------------------------------------------------------------------------------------------------------
# export
# ------------------------------------------------------------------------------------------------------------------
def export_controller(directory, frame: MovingFrame, problem: OrbitalProblem, riccati: PeriodicRiccatiSolution, *,
                      series: SeriesSolution | None = None, name: str = "orbit_controller", trust: float = TRUST,
                      check: bool = True, compiler: str | None = None, description: str = "") -> ExportedController:
    """Write the C controller ``u = feedback(z)`` (Theorem 3's feedback from the measured state) and check it.

    Parameters
    ----------
    directory : path-like
        Created if missing; the six files are written there (see :attr:`ExportedController.files`).
    frame : MovingFrame
        Hale's frame of the orbit (eq. (3) [def_trafo_Hale]), from :func:`~orbitlib.core.frame.hale_frame`.
    problem : OrbitalProblem
        Problem 1 on ``transverse_system(frame.orbit.system, frame)``: the weights ``Q(x0)``, ``R``.
    riccati : PeriodicRiccatiSolution
        Its periodic Riccati solution (eq. (11) [p1Riccati]): the linear feedback and the fallback.
    series : SeriesSolution, optional
        The series of the HJE (:func:`~orbitlib.synthesis.series.solve_series`); None exports the linear feedback.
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
    ExportedController
        The files, the tabled harmonics and the check's errors.

    Raises
    ------
    ControllerExportError
        The inputs do not fit (no :class:`~orbitlib.core.frame.MovingFrame`, a problem or series of another frame,
        a bad name or trust), the gain is not resolved, or the compiled C disagrees with Python at the check states.
    CompilationError
        ``check`` is set but the C does not compile (or there is no compiler: pass ``check=False`` to write the
        files unchecked).
    """
    _check_inputs(frame, problem, riccati, series, name, trust)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sizes = _model_code(frame, problem, directory, name)
    data, modes = _data_header(frame, problem, riccati, series, trust, sizes, name)
    (directory / f"{name}_data.h").write_text(data)
    method = "series" if series is not None else "linear"
    method_text = (f"the degree-{series.degree} series of the HJE, u = -1/2 R^-1 G(x)^T dV/dx with "
                   "G(x) = Dpsi(x)^-1 g(z) (Theorem 3)" if series is not None else
                   "the linear PRE feedback u = -K(x0) xa, K = 1/2 R^-1 ga^T P (eq. (11))")
    values = {"NAME": name, "UNAME": name.upper(), "N": problem.n, "M": problem.m, "PERIOD": repr(float(problem.period)),
              "DESCRIPTION": description or f"{frame.orbit.system.name}: n = {problem.n}, m = {problem.m}",
              "METHOD": method, "METHOD_TEXT": method_text, "MAX_ITER": _MAX_ITER,
              "SCAN": min(8 * frame.gamma.modes + 64, 2048), "RHO": f"{frame.tube_radius:.6g}", "TRUST": f"{trust:g}",
              "MIN_DOMAIN": f"{MIN_DOMAIN:g}", "R": _matrix_text(problem.R)}
    for template, target in zip(_TEMPLATES, (f"{name}.h", f"{name}.c", f"{name}_sim.c")):
        (directory / target).write_text(render_template(template, values))
    files = tuple(directory / f for f in (f"{name}.h", f"{name}.c", f"{name}_data.h", f"{name}_model.c",
                                          f"{name}_model.h", f"{name}_sim.c"))
    exported = ExportedController(name, directory, files, problem.n, problem.m, method,
                                  None if series is None else series.degree, float(problem.period),
                                  float(frame.tube_radius), float(trust), modes)
    if not check:
        return exported
    result = _check_compiled(exported, frame, riccati, series, compiler)
    return ExportedController(**{**exported.__dict__, "check": result})


def _check_states(frame: MovingFrame, count: int = 6) -> np.ndarray:
    """Transverse states on rings ``|xa| = 0.1 rho, 0.5 rho`` at ``count`` phases, random directions (seeded)."""
    rng = np.random.default_rng(2026)
    rows = []
    for x0 in uniform_nodes(frame.period, count) + 0.1 * frame.period / count:
        for r in (0.1, 0.5):
            d = rng.normal(size=frame.n - 1)
            rows.append(np.r_[x0, r * frame.tube_radius * d / np.linalg.norm(d)])
    return np.array(rows)


def _scaled(error: np.ndarray, reference: np.ndarray) -> float:
    """``max |error|`` relative to ``max(1, max |reference|)``."""
    return float(np.max(np.abs(error))) / max(1.0, float(np.max(np.abs(reference))))


def _check_compiled(exported: ExportedController, frame, riccati, series, compiler) -> dict:
    """Compile in a scratch folder as deployed (``-O2``), evaluate at the check states cold (a fresh state each) and
    warm (one state carried from each check state to the next, as along a trajectory), compare with Python."""
    with tempfile.TemporaryDirectory(prefix="orbitlib-controller-") as tmp:
        for p in exported.files:
            shutil.copy(p, tmp)
        scratch = ExportedController(**{**exported.__dict__, "directory": Path(tmp)})
        compiled = compile_controller(scratch, flags=("-O2",), compiler=compiler)
    X = _check_states(frame)
    T = frame.period
    worst = {"coordinates": 0.0, "input": 0.0, "hje_residual": 0.0}
    cold, warm_state = compiled.new_state(), compiled.new_state()
    for x in X:
        z = frame.to_z(x)
        x_ref = frame.to_x(z)
        if series is not None:
            u_ref = series.feedback(x_ref)
            rel_ref = series.relative_hje_residual(x_ref)
        else:
            u_ref, rel_ref = -riccati.gain(x_ref[0]) @ x_ref[1:], 0.0
        for warm in (False, True):
            if not warm:
                compiled.init_state(cold)
            out = compiled(z, warm_state if warm else cold)
            if out.status != 0 and not (out.status == 1 and rel_ref > exported.trust):
                raise ControllerExportError(f"the compiled controller returned status {out.status} "
                                            f"({STATUS.get(out.status)}) at z = {z.tolist()} (x = {x_ref.tolist()})")
            dx = out.x - x_ref
            dx[0] = (dx[0] + 0.5 * T) % T - 0.5 * T
            worst["coordinates"] = max(worst["coordinates"], _scaled(dx, z))
            if out.status == 0:
                worst["input"] = max(worst["input"], _scaled(out.u - u_ref, u_ref))
            worst["hje_residual"] = max(worst["hje_residual"], abs(out.hje_residual - rel_ref) / max(1e-3, rel_ref))
    limits = {"coordinates": 1e-10, "input": 1e-9, "hje_residual": 1e-6}
    bad = {k: v for k, v in worst.items() if not v <= limits[k]}
    if bad:
        raise ControllerExportError("the compiled controller does not reproduce the Python coordinates and feedback: "
                                    + ", ".join(f"{k} error {v:.2e} > {limits[k]:g}" for k, v in bad.items()))
    return {"states": int(len(X)), "calls": int(2 * len(X)), **{f"max_{k}_error": v for k, v in worst.items()}}


# ------------------------------------------------------------------------------------------------------------------
# the compiled controller
# ------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerOutput:
    """One call of the C controller.

    Attributes
    ----------
    u : numpy.ndarray
        The input, shape ``(m,)``.
    status : int
        0 ok, 1 series not trusted, 2 outside Hale's coordinates, 3 bad input (:data:`STATUS`).
    x : numpy.ndarray
        The transverse coordinates ``(x0, xa)`` it found (NaN outside the coordinates).
    hje_residual : float
        The series' relative HJE residual at ``x`` (0 for the linear feedback).
    iterations : int
        Newton steps on the foot-point condition.
    scanned : bool
        Whether the orbit was scanned (a cold start).
    """

    u: np.ndarray
    status: int
    x: np.ndarray
    hje_residual: float
    iterations: int
    scanned: bool


@dataclass(frozen=True)
class ControllerLoop:
    """The plant ``z' = f(z) + g(z) u`` in closed loop with the compiled controller (:meth:`CompiledController.simulate`).

    Attributes
    ----------
    t : numpy.ndarray
        Output times, shape ``(N,)``.
    z : numpy.ndarray
        The plant's states, shape ``(N, n)``.
    x : numpy.ndarray
        The controller's coordinates ``(x0, xa)`` at those states, shape ``(N, n)``.
    u : numpy.ndarray
        Its inputs, shape ``(N, m)``.
    J : numpy.ndarray
        The cost accumulated up to each time (eq. (5) [cost_new_coordinates]).
    worst_status : int
        The worst status of all calls (0: every call was ok; 1: the series was not trusted somewhere).
    calls : int
        Controller calls made by the integrator.
    """

    t: np.ndarray
    z: np.ndarray
    x: np.ndarray
    u: np.ndarray
    J: np.ndarray
    worst_status: int
    calls: int

    @property
    def cost(self) -> float:
        """The cost over the whole horizon."""
        return float(self.J[-1])


def _check_number(what: str, value, *, low: float, high: float = np.inf) -> None:
    """:class:`~orbitlib.errors.InvalidSettingsError` unless ``low < value < high`` (a finite real number)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (low < value < high) \
            or not np.isfinite(value):
        raise InvalidSettingsError(f"{what} must be a finite number in ({low:g}, {high:g}), got {value!r}")


def _state_type(n: int, m: int) -> type:
    class State(ctypes.Structure):
        _fields_ = [("fallback", ctypes.c_int), ("u_max", ctypes.c_double * m), ("warm", ctypes.c_int),
                    ("x0", ctypes.c_double), ("x", ctypes.c_double * n), ("hje_residual", ctypes.c_double),
                    ("newton_iterations", ctypes.c_int), ("scanned", ctypes.c_int), ("status", ctypes.c_int)]
    return State


@dataclass(frozen=True)
class CompiledController:
    """The exported controller compiled into a shared library and loaded with ``ctypes``.

    Made by :func:`compile_controller`. ``compiled(z, state)`` calls ``<name>(state, z, u)``; a state from
    :meth:`new_state` carries the warm start between calls, as in a control loop.

    Attributes
    ----------
    exported : ExportedController
        What was compiled.
    library : Path
        The shared library.
    """

    exported: ExportedController
    library: Path
    _lib: object = field(repr=False, compare=False)
    _state_type: type = field(repr=False, compare=False)

    def new_state(self, *, fallback: bool = False, u_max=None):
        """A fresh ``<name>_state`` (a cold start).

        Parameters
        ----------
        fallback : bool, optional
            Return the saturated linear feedback where the series is not trusted.
        u_max : array_like, optional
            Its bounds ``|u_i| <= u_max[i]``, one positive number or ``m`` of them (``inf``: no bound; None: no
            bounds).

        Returns
        -------
        ctypes.Structure
            The state, initialised by ``<name>_init``.

        Raises
        ------
        InvalidSettingsError
            ``u_max`` does not have 1 or ``m`` entries, or one is NaN or not positive.
        """
        return controller_state(self._lib, self.exported.name, self._state_type, self.exported.m, fallback=fallback,
                                u_max=u_max)

    def init_state(self, state) -> None:
        """Reset ``state`` to a cold start (``<name>_init``: no fallback, no bounds).

        Parameters
        ----------
        state : ctypes.Structure
            A state of :meth:`new_state`.

        Returns
        -------
        None
            ``state`` is reset in place.
        """
        getattr(self._lib, f"{self.exported.name}_init")(ctypes.byref(state))

    def _vector(self, z) -> np.ndarray:
        z = np.ascontiguousarray(np.asarray(z, dtype=float).reshape(-1))
        if z.size != self.exported.n:
            raise ControllerExportError(f"{self.exported.name}: z must have n = {self.exported.n} entries, got {z.size}")
        return z

    def __call__(self, z, state=None) -> ControllerOutput:
        """``u = <name>(state, z)``.

        Parameters
        ----------
        z : array_like
            The plant's state, shape ``(n,)``.
        state : ctypes.Structure, optional
            The caller's state (warm start); None uses a fresh one (a cold start).

        Returns
        -------
        ControllerOutput
            The input, the status and the diagnosis.

        Raises
        ------
        ControllerExportError
            ``z`` does not have ``n`` entries.
        """
        z = self._vector(z)
        state = self.new_state() if state is None else state
        u = np.zeros(self.exported.m)
        ptr = ctypes.POINTER(ctypes.c_double)
        status = getattr(self._lib, self.exported.name)(ctypes.byref(state), z.ctypes.data_as(ptr),
                                                        u.ctypes.data_as(ptr))
        return ControllerOutput(u, int(status), np.array(state.x[:]), float(state.hje_residual),
                                int(state.newton_iterations), bool(state.scanned))

    def simulate(self, system, z0, horizon: float, *, rtol: float = 1e-11, samples: int = 2001,
                 max_calls: int = 2_000_000, **state_settings) -> ControllerLoop:
        """The plant in closed loop with this controller (one warm-started state), integrated by scipy's DOP853.

        The running cost ``1/2 xa^T Q(x0) xa + u^T R u`` at the controller's coordinates is integrated with the state.

        Parameters
        ----------
        system : ControlSystem
            The plant ``z' = f(z) + g(z) u`` (its Python model; :meth:`plant` is the exported one).
        z0 : array_like
            The initial state.
        horizon : float
            The length of the simulation.
        rtol : float, optional
            The integrator's relative tolerance (absolute: ``rtol / 10``).
        samples : int, optional
            Output times.
        max_calls : int, optional
            A bound on the controller calls.
        **state_settings
            ``fallback``, ``u_max`` of :meth:`new_state`.

        Returns
        -------
        ControllerLoop
            The trajectory and its cost.

        Raises
        ------
        InvalidSettingsError
            ``system`` is not a :class:`~orbitlib.core.system.ControlSystem` of the controller's ``n`` and ``m``, or
            ``horizon``, ``rtol``, ``samples`` or ``max_calls`` is out of range.
        OutsideTubeError
            A call found no coordinates (status 2 or 3): the loop left Hale's tube.
        IntegrationError
            The integrator failed or needed more than ``max_calls`` calls.
        """
        from scipy.integrate import solve_ivp

        z0 = self._vector(z0)
        n, m = self.exported.n, self.exported.m
        if not isinstance(system, ControlSystem) or (system.n, system.m) != (n, m):
            raise InvalidSettingsError(f"system must be the ControlSystem the controller was built for (n = {n}, "
                                       f"m = {m}), got {system!r}")
        _check_number("horizon", horizon, low=0.0)
        _check_number("rtol", rtol, low=0.0, high=1.0)
        for what, value, least in (("samples", samples, 2), ("max_calls", max_calls, 1)):
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
                raise InvalidSettingsError(f"{what} must be an integer >= {least}, got {value!r}")
        state = self.new_state(**state_settings)
        worst, calls = 0, 0

        def rhs(t, y):
            nonlocal worst, calls
            calls += 1
            if calls > max_calls:
                raise IntegrationError(f"the closed loop needed more than {max_calls} controller calls by t = {t:.4g}")
            out = self(y[:n], state)
            if out.status >= 2:
                raise OutsideTubeError(f"the closed loop left Hale's coordinates at t = {t:.4g}, z = "
                                       f"{np.array2string(y[:n], precision=4)} (controller status {out.status}, "
                                       f"{STATUS[out.status]})")
            worst = max(worst, out.status)
            return np.r_[system.rhs(y[:n], out.u), self.stage_cost(state, out.u)]

        t = np.linspace(0.0, float(horizon), int(samples))
        sol = solve_ivp(rhs, (0.0, float(horizon)), np.r_[z0, 0.0], method="DOP853", t_eval=t, rtol=rtol,
                        atol=rtol / 10)
        if not sol.success:
            raise IntegrationError(f"the closed loop with the compiled controller failed: {sol.message}")
        Y = sol.y.T
        probe = self.new_state(**state_settings)
        outs = [self(y[:n], probe) for y in Y]
        return ControllerLoop(sol.t, Y[:, :n], np.array([o.x for o in outs]), np.array([o.u for o in outs]), Y[:, n],
                              worst, calls)

    def closed_loop_rk4(self, z0, h: float, steps: int) -> tuple[np.ndarray, float, int]:
        """The pure-C closed loop of ``<name>_sim.c``: ``steps`` RK4 steps of length ``h`` from ``z0``.

        Parameters
        ----------
        z0 : array_like
            The initial state.
        h : float
            The step.
        steps : int
            The number of steps.

        Returns
        -------
        tuple
            ``(z_end, cost, worst status)``.

        Raises
        ------
        InvalidSettingsError
            ``h`` is not a positive number or ``steps`` not a positive integer.
        """
        z0 = self._vector(z0)
        _check_number("h", h, low=0.0)
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
            raise InvalidSettingsError(f"steps must be a positive integer, got {steps!r}")
        z_end = np.zeros(self.exported.n)
        cost = ctypes.c_double(0.0)
        ptr = ctypes.POINTER(ctypes.c_double)
        fn = getattr(self._lib, f"{self.exported.name}_closed_loop_rk4")
        status = fn(z0.ctypes.data_as(ptr), ctypes.c_double(h), ctypes.c_long(int(steps)),
                    z_end.ctypes.data_as(ptr), ctypes.byref(cost))
        return z_end, float(cost.value), int(status)

    def plant(self, z, u) -> np.ndarray:
        """``z' = f(z) + g(z) u`` from the exported model (``<name>_plant``).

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
        """
        z = self._vector(z)
        return plant_call(self._lib, self.exported.name, z, np.asarray(u, dtype=float).reshape(self.exported.m))

    def stage_cost(self, state, u) -> float:
        """The running cost ``1/2 xa^T Q(x0) xa + u^T R u`` at the state's last coordinates (``<name>_stage_cost``).

        Parameters
        ----------
        state : ctypes.Structure
            The state of the last call.
        u : array_like
            The input.

        Returns
        -------
        float
            The running cost.
        """
        u = np.ascontiguousarray(np.asarray(u, dtype=float).reshape(self.exported.m))
        return float(getattr(self._lib, f"{self.exported.name}_stage_cost")(
            ctypes.byref(state), u.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))


def compile_controller(exported: ExportedController, *, flags: Sequence[str] = ("-O2",), compiler: str | None = None,
                       timeout: float = 300.0) -> CompiledController:
    """Compile ``<name>.c``, ``<name>_model.c`` and ``<name>_sim.c`` into a shared library and load it (``ctypes``).

    Parameters
    ----------
    exported : ExportedController
        The files of :func:`export_controller`.
    flags : sequence of str, optional
        Compiler flags (default ``-O2``, as deployed).
    compiler : str, optional
        The C compiler (default ``gcc``).
    timeout : float, optional
        Seconds the compiler may take.

    Returns
    -------
    CompiledController
        The loaded controller.

    Raises
    ------
    ControllerExportError
        ``exported`` is not an :class:`ExportedController`.
    CompilationError
        The compiler is missing or fails, or the library does not load.
    """
    if not isinstance(exported, ExportedController):
        raise ControllerExportError(f"compile_controller needs the ExportedController of export_controller, got "
                                    f"{type(exported).__name__}")
    name, d = exported.name, exported.directory
    library, lib = build_shared_library(d, (*exported.sources, exported.sim_source), name, compiler=compiler,
                                        flags=flags, timeout=timeout, caller="compile_controller",
                                        depends=(d / f"{name}.h", d / f"{name}_data.h", d / f"{name}_model.h"))
    dbl = ctypes.POINTER(ctypes.c_double)
    State = _state_type(exported.n, exported.m)
    sp = ctypes.POINTER(State)
    signatures = {name: ([sp, dbl, dbl], ctypes.c_int), f"{name}_init": ([sp], None),
                  f"{name}_coordinates": ([sp, dbl, dbl], ctypes.c_int), f"{name}_stage_cost": ([sp, dbl], ctypes.c_double),
                  f"{name}_plant": ([dbl, dbl, dbl], None),
                  f"{name}_closed_loop_rk4": ([dbl, ctypes.c_double, ctypes.c_long, dbl, dbl], ctypes.c_int)}
    bind_symbols(lib, library, signatures, "compile_controller")
    return CompiledController(exported, library, lib, State)


# ------------------------------------------------------------------------------------------------------------------
# ctypes helpers shared with the controller across impacts (orbitlib.synthesis.hybrid_controller)
# ------------------------------------------------------------------------------------------------------------------
def controller_state(lib, name: str, state_type: type, m: int, *, fallback: bool = False, u_max=None):
    """A fresh ``<name>_state`` of a loaded controller: initialised by ``<name>_init``, then its ``fallback`` and
    bounds ``u_max`` set.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded library.
    name : str
        The controller's name.
    state_type : type
        The ``ctypes.Structure`` of its state (with ``fallback`` and ``u_max`` fields).
    m : int
        The input dimension.
    fallback : bool, optional
        Return the saturated linear feedback where the series is not trusted.
    u_max : array_like, optional
        Its bounds ``|u_i| <= u_max[i]``, one positive number or ``m`` of them (``inf``: no bound; None: no bounds).

    Returns
    -------
    ctypes.Structure
        The state.

    Raises
    ------
    InvalidSettingsError
        ``u_max`` does not have 1 or ``m`` entries, or one is NaN or not positive.
    """
    state = state_type()
    getattr(lib, f"{name}_init")(ctypes.byref(state))
    state.fallback = int(bool(fallback))
    if u_max is not None:
        bounds = np.asarray(u_max, dtype=float).reshape(-1)
        if bounds.size not in (1, m) or not np.all(bounds > 0):
            raise InvalidSettingsError(f"u_max must be one positive bound or m = {m} of them (inf: no bound), got "
                                       f"{u_max!r}")
        for i, b in enumerate(np.broadcast_to(bounds, (m,))):
            state.u_max[i] = b
    return state


def plant_call(lib, name: str, z: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``z' = f(z) + g(z) u`` from a loaded controller's exported model (``<name>_plant``).

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded library.
    name : str
        The controller's name.
    z : numpy.ndarray
        The state, ``n`` entries.
    u : numpy.ndarray
        The input, ``m`` entries.

    Returns
    -------
    numpy.ndarray
        ``z'``.
    """
    z = np.ascontiguousarray(z, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    dz = np.zeros(z.size)
    ptr = ctypes.POINTER(ctypes.c_double)
    getattr(lib, f"{name}_plant")(z.ctypes.data_as(ptr), u.ctypes.data_as(ptr), dz.ctypes.data_as(ptr))
    return dz


def bind_symbols(lib, library: Path, signatures: dict, caller: str) -> None:
    """Set the ``ctypes`` argument and result types of a loaded library's functions.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded library.
    library : Path
        Its file (for messages).
    signatures : dict
        ``symbol -> (argtypes, restype)``.
    caller : str
        The public function named in messages.

    Returns
    -------
    None
        The functions are typed in place.

    Raises
    ------
    CompilationError
        A symbol is missing.
    """
    for symbol, (args, res) in signatures.items():
        try:
            fn = getattr(lib, symbol)
        except AttributeError as exc:
            raise CompilationError(f"{caller}: {library} has no symbol {symbol}") from exc
        fn.argtypes, fn.restype = args, res
