"""Make targets of the paper's reproduction: ``python -m orbitlib.reproduction {report,tables,figures,cases}``.

* ``report``: ``book/_generated/reproduction.csv`` and the summary fragments (:mod:`orbitlib.paper.report`);
* ``tables``: Tables 1-2 as CSV (:mod:`orbitlib.paper.tables`);
* ``figures``: every figure as PNG and SVG (:mod:`orbitlib.paper.figures`);
* ``cases`` (also ``beyond``): Sections 3-5 end to end per case, ``book/_generated/cases/<case>.json``
  (:mod:`orbitlib.paper.cases`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["main"]


def main(argv=None) -> int:
    """``python -m orbitlib.reproduction {report,tables,figures,cases} [--out DIR]``.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``): the target (``report``, ``tables``, ``figures``, ``cases`` or
        ``beyond``) and ``--out DIR`` (default ``book/_generated``).

    Returns
    -------
    int
        0 once the target's files are written (argparse exits with status 2 on bad arguments).
    """
    parser = argparse.ArgumentParser(prog="python -m orbitlib.reproduction", description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["report", "tables", "figures", "cases", "beyond"])
    parser.add_argument("--out", default="book/_generated", help="output folder (default book/_generated)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.what == "report":
        from .paper.report import build_report, group_summary, reproduced_summary, summary, write_report

        rows = build_report()
        path = write_report(out, rows)
        print(f"reproduction report: {path}")
        print(f"{len(rows)} printed numbers, reproduced: " + ", ".join(f"{v} {k}" for k, v in reproduced_summary(rows).items()))
        print(f"{'group':<28} {'as stated':>9} {'under E':>8} {'errata':<8} {'unexplained':>11}  tolerance")
        for g in group_summary(rows):
            print(f"{g['group']:<28} {g['as stated']:>9} {g['under E']:>8} {g['errata']:<8} {g['unexplained']:>11}  "
                  f"{g['tolerance']}")
        print(f"stated setting alone (printed precision): {summary(rows)}")
    elif args.what == "tables":
        from .paper.tables import write_tables

        for p in write_tables(out / "tables"):
            print(f"table: {p}")
    elif args.what in ("cases", "beyond"):
        from .paper.cases import write_cases

        for p in write_cases(out / "cases"):
            print(f"case: {p}")
    else:
        from .paper.figures import write_figures

        for p in write_figures(out / "figures"):
            print(f"figure: {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
