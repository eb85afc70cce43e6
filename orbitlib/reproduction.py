"""Make targets of the paper's reproduction: ``python -m orbitlib.reproduction {report,tables,figures,cases} ...``.

* ``report``: ``book/_generated/reproduction.csv`` and the summary fragments (:mod:`orbitlib.paper.report`);
* ``tables``: Tables 1-2 as CSV (:mod:`orbitlib.paper.tables`);
* ``figures``: every figure as PNG and SVG (:mod:`orbitlib.paper.figures`);
* ``cases`` (also ``beyond``): Sections 3-5 end to end per case, ``book/_generated/cases/<case>.json``
  (:mod:`orbitlib.paper.cases`);
* ``book-figures``: only the figures the book's pages include (:func:`book_figures`; the notebooks draw theirs).

``make book`` runs ``report book-figures``: the book's pages need nothing else from ``book/_generated/``.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

__all__ = ["book_figures", "main"]


def _report(out: Path) -> None:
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


def _tables(out: Path) -> None:
    from .paper.tables import write_tables

    for p in write_tables(out / "tables"):
        print(f"table: {p}")


def _cases(out: Path) -> None:
    from .paper.cases import write_cases

    for p in write_cases(out / "cases"):
        print(f"case: {p}")


def _figures(out: Path, names=None) -> None:
    from .paper.figures import write_figures

    for p in write_figures(out / "figures", names):
        print(f"figure: {p}")


def book_figures(book: Path) -> list[str]:
    """The figures that the book's pages include from ``_generated/figures/`` (the notebooks draw their own).

    Parameters
    ----------
    book : path-like
        The book's folder (its ``*.md`` pages are read).

    Returns
    -------
    list of str
        Keys of :data:`orbitlib.paper.figures.FIGURES`, sorted.
    """
    from .paper.figures import FIGURES

    named = {m for page in sorted(Path(book).glob("*.md"))
             for m in re.findall(r"_generated/figures/([\w-]+)\.png", page.read_text(encoding="utf-8"))}
    return sorted(named & set(FIGURES))


def _book_figures(out: Path) -> None:
    _figures(out, book_figures(out.parent))


_TARGETS = {"report": _report, "tables": _tables, "figures": _figures, "cases": _cases, "beyond": _cases,
            "book-figures": _book_figures}


def main(argv=None) -> int:
    """``python -m orbitlib.reproduction TARGET [TARGET ...] [--out DIR]``: the targets in the order given.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``): one or more targets (``report``, ``tables``, ``figures``,
        ``cases``, ``beyond`` or ``book-figures``; several in one process share what each loads) and ``--out DIR``
        (default ``book/_generated``, whose parent is the book's folder).

    Returns
    -------
    int
        0 once the targets' files are written (argparse exits with status 2 on bad arguments).
    """
    parser = argparse.ArgumentParser(prog="python -m orbitlib.reproduction", description=__doc__.splitlines()[0])
    parser.add_argument("what", nargs="+", choices=sorted(_TARGETS))
    parser.add_argument("--out", default="book/_generated", help="output folder (default book/_generated)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    for target in dict.fromkeys(_TARGETS[w] for w in args.what):  # each once, in the order given
        target(out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
