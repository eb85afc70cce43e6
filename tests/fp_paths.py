"""Other floating-point paths for ``make test-fp-paths``: which SIMD loops to switch off, and which paths are active.

``python tests/fp_paths.py disable`` prints numpy's dispatched CPU-feature groups (``X86_V3 X86_V4 ...`` on x86,
``ASIMDHP ...`` on ARM), the value of ``NPY_DISABLE_CPU_FEATURES`` that leaves numpy on its baseline loops.
``python tests/fp_paths.py show`` prints the OpenBLAS kernel and the numpy features in effect, so a log shows that
the rerun really took other paths.
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys


def dispatched_features() -> list[str]:
    """numpy's dispatched (non-baseline) CPU-feature groups on this build.

    Returns
    -------
    list of str
        The names ``NPY_DISABLE_CPU_FEATURES`` accepts.
    """
    from numpy._core._multiarray_umath import __cpu_dispatch__

    return list(__cpu_dispatch__)


def openblas_cores() -> dict[str, str]:
    """The OpenBLAS kernel each bundled OpenBLAS (numpy's, scipy's) runs with.

    Returns
    -------
    dict
        Library file name -> core name (``"Haswell"``, ``"Zen"``, ``"Katmai"``, ...).
    """
    import numpy
    import scipy

    out = {}
    for pkg in (numpy, scipy):
        libs = os.path.join(os.path.dirname(pkg.__file__), "..", f"{pkg.__name__}.libs", "*openblas*")
        for lib in glob.glob(libs):
            handle = ctypes.CDLL(lib)
            for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
                fn = getattr(handle, name, None)
                if fn is not None:
                    fn.restype = ctypes.c_char_p
                    out[os.path.basename(lib)] = fn().decode()
                    break
    return out


def main(argv: list[str]) -> int:
    """``disable`` or ``show`` (see the module's docstring).

    Parameters
    ----------
    argv : list of str
        The command-line arguments.

    Returns
    -------
    int
        The exit status.
    """
    if argv == ["disable"]:
        print(" ".join(dispatched_features()))
        return 0
    if argv == ["show"]:
        from numpy._core._multiarray_umath import __cpu_features__

        active = [f for f in dispatched_features() if __cpu_features__.get(f)]
        print(f"OpenBLAS kernels: {openblas_cores()}; numpy dispatched features active: {active or 'none'} "
              f"(NPY_DISABLE_CPU_FEATURES={os.environ.get('NPY_DISABLE_CPU_FEATURES', '')!r})")
        return 0
    print("usage: python tests/fp_paths.py {disable|show}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
