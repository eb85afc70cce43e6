"""The book's plotting style: the Okabe-Ito palette (colour-blind safe) shared by the figures and the notebooks.

Kept apart from :mod:`orbitlib.paper.figures` so that a notebook that only borrows the colours does not depend on
(and is not re-executed for) the figure code.
"""

from __future__ import annotations

__all__ = ["OKABE_ITO", "pyplot"]

#: Colour-blind-safe palette (Okabe-Ito).
OKABE_ITO = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]


def pyplot():
    """``matplotlib.pyplot``, imported on first use (the backend is left alone: inline in Jupyter, headless elsewhere).

    Returns
    -------
    matplotlib.pyplot
        The module.
    """
    import matplotlib.pyplot as plt

    return plt
