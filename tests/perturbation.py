"""The noise floor of a computation: how far its result moves when its inputs move at rounding level.

A tolerance below that spread makes a test pass or fail by chance (the BLAS kernels, SIMD paths and libm of another
machine are such a perturbation). :func:`spread_under_perturbation` reruns ``fn`` on inputs multiplied by
``1 + rel * N(0, 1)`` elementwise (every float array or float among them; ints, bools and other objects are passed
unchanged) and reports the largest deviation from the unperturbed result. Tests use it to keep their tolerances
at least ``10x`` above the measured spread (``assert_tolerance_above_noise``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Spread", "perturbed", "spread_under_perturbation", "assert_tolerance_above_noise"]


@dataclass(frozen=True)
class Spread:
    """The unperturbed result and its largest deviations over the draws.

    Attributes
    ----------
    base : numpy.ndarray
        ``fn(*inputs)``.
    absolute, relative : float
        ``max |fn(perturbed) - base|`` and that divided by ``max |base|`` (``absolute`` when ``base`` is 0).
    draws : int
        Number of perturbed evaluations.
    """

    base: np.ndarray
    absolute: float
    relative: float
    draws: int


def perturbed(value, rel: float, rng: np.random.Generator):
    """``value`` with every float entry multiplied by ``1 + rel * N(0, 1)`` (containers are walked).

    Parameters
    ----------
    value : object
        A float, a float array, or a tuple / list / dict of them; anything else is returned unchanged.
    rel : float
        Relative size of the perturbation.
    rng : numpy.random.Generator
        The random source.

    Returns
    -------
    object
        The perturbed copy.
    """
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        return value
    if isinstance(value, (float, np.floating)):
        return float(value) * (1.0 + rel * rng.standard_normal())
    if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating):
        return value * (1.0 + rel * rng.standard_normal(value.shape))
    if isinstance(value, (tuple, list)):
        return type(value)(perturbed(v, rel, rng) for v in value)
    if isinstance(value, dict):
        return {k: perturbed(v, rel, rng) for k, v in value.items()}
    return value


def spread_under_perturbation(fn, inputs: tuple, *, rel: float = 1e-14, draws: int = 8, seed: int = 0) -> Spread:
    """The spread of ``fn(*inputs)`` under relative perturbations of its float inputs.

    Parameters
    ----------
    fn : callable
        Returns a float or an array (of a fixed shape).
    inputs : tuple
        Positional arguments of ``fn``.
    rel : float, optional
        Relative size of the perturbation (default ``1e-14``: a few ulps, what another machine's rounding does).
    draws : int, optional
        Number of perturbed evaluations.
    seed : int, optional
        Seed of the draws (the measurement is repeatable).

    Returns
    -------
    Spread
        The base value and the largest absolute and relative deviations.
    """
    if draws < 1 or not rel > 0:
        raise ValueError("draws >= 1 and rel > 0 are needed")
    rng = np.random.default_rng(seed)
    base = np.asarray(fn(*inputs), dtype=float)
    dev = 0.0
    for _ in range(draws):
        value = np.asarray(fn(*perturbed(tuple(inputs), rel, rng)), dtype=float)
        dev = max(dev, float(np.max(np.abs(value - base))))
    scale = float(np.max(np.abs(base))) if base.size else 0.0
    return Spread(base, dev, dev / scale if scale > 0 else dev, draws)


def assert_tolerance_above_noise(tolerance: float, spread: float, factor: float = 10.0, what: str = "") -> None:
    """Fail when ``tolerance < factor * spread``: the assertion it guards would pass or fail by chance.

    Parameters
    ----------
    tolerance : float
        The test's tolerance (in the units of ``spread``).
    spread : float
        The measured spread (:attr:`Spread.absolute` or :attr:`Spread.relative`).
    factor : float, optional
        Required margin.
    what : str, optional
        Name of the quantity, for the message.
    """
    assert tolerance >= factor * spread, (
        f"{what}: tolerance {tolerance:.1e} is less than {factor:g}x the spread {spread:.1e} under rounding-level "
        "perturbations of the inputs; the assertion would pass or fail by chance")
