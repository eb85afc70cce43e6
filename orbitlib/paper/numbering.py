"""The paper's own numbering of its results (lemmas, propositions, theorems, ...), as its LaTeX source produces it.

The book and the library name results the way the paper prints them. :func:`results_from_tex` replays what LaTeX
does with the counters of ``paper.tex``: the ``\\newtheorem`` declarations (own counter, a shared one
``\\newtheorem{lemma}[theorem]{Lemma}``, or one numbered within sections ``\\newtheorem{x}{X}[section]``), the
sections, ``\\appendices``, ``\\setcounter{x}{0}`` and ``\\renewcommand{\\thex}{\\Roman{section}.\\arabic{x}}``. In
``paper.tex`` every environment has its own counter through the body (Lemma 1-7, Proposition 1-3, Theorem 1-3, ...),
and Appendix A numbers them I.1, I.2, ... . Where the number depends on the document class (the ``\\AtAppendix``
hooks of ``apptools`` with IEEEtran's ``\\appendices``, in Appendix B) the number is left empty and the result is to
be named by its label. ``data/paper_results.csv`` holds the result for ``paper.tex``; ``tests/test_paper_numbering.py``
checks it against the source and every result named in the book against it.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from importlib import resources

__all__ = ["PaperResult", "results_from_tex", "load_paper_results", "named_results", "ABBREVIATIONS"]

#: Abbreviations of result kinds as the book writes them.
ABBREVIATIONS = {"Thm.": "Theorem", "Prop.": "Proposition", "Lem.": "Lemma", "Def.": "Definition", "Rem.": "Remark"}


@dataclass(frozen=True)
class PaperResult:
    """One numbered environment of the paper: kind (``"Lemma"``), number (``"3"``, ``"I.1"``, ``""``), label, line."""

    kind: str
    number: str
    label: str
    line: int


def _roman(n: int) -> str:
    out, vals = "", [(10, "X"), (9, "IX"), (5, "V"), (4, "IV"), (1, "I")]
    for v, s in vals:
        while n >= v:
            out, n = out + s, n - v
    return out


_EVENT = re.compile(r"\\newtheorem\{(?P<nt>\w+)\}(?:\[(?P<shared>\w+)\])?\{(?P<name>[^}]*)\}(?:\[(?P<within>\w+)\])?"
                    r"|\\AtAppendix\{\\counterwithin\{(?P<cw>\w+)\}"
                    r"|\\section(?P<star>\*?)\{"
                    r"|\\appendices\b|\\appendix\b"
                    r"|\\setcounter\{(?P<sc>\w+)\}\{0\}"
                    r"|\\renewcommand\{\\the(?P<rn>\w+)\}\{\\Roman\{section\}\.\\arabic\{\w+\}\}"
                    r"|\\begin\{(?P<env>\w+)\}")


def _strip_comments(text: str) -> str:
    return re.sub(r"(?<!\\)%.*", "", text)


def results_from_tex(text: str) -> list[PaperResult]:
    """Every numbered theorem-like environment of a LaTeX source, in order, with the number LaTeX gives it.

    Parameters
    ----------
    text : str
        The LaTeX source (comments are ignored).

    Returns
    -------
    list of PaperResult
        In the order of the source; ``number`` is empty where it depends on the document class.
    """
    text = _strip_comments(text)
    envs: dict[str, tuple[str, str, str | None]] = {}   # env -> (name, counter, within)
    hooked: set[str] = set()
    counters: dict[str, int] = {}
    roman: set[str] = set()
    reset_here: set[str] = set()
    section, appendix, out = 0, False, []
    for m in _EVENT.finditer(text):
        g = m.group
        if g("nt"):
            envs[g("nt")] = (g("name"), g("shared") or g("nt"), g("within"))
        elif g("cw"):
            hooked.add(g("cw"))
        elif m.group(0).startswith("\\section"):
            if not g("star"):
                section += 1
                reset_here = set()
                for _env, (_n, counter, within) in envs.items():
                    if within == "section":
                        counters[counter] = 0
        elif m.group(0) in ("\\appendices", "\\appendix"):
            appendix, section = True, 0
        elif g("sc"):
            counters[g("sc")] = 0
            reset_here.add(g("sc"))
        elif g("rn"):
            roman.add(g("rn"))
        elif g("env") in envs:
            name, counter, within = envs[g("env")]
            counters[counter] = counters.get(counter, 0) + 1
            n = counters[counter]
            if appendix and counter in hooked and counter not in reset_here:
                number = ""  # depends on whether the class runs the \AtAppendix hooks: name it by its label
            elif counter in roman or g("env") in roman:
                number = f"{_roman(section)}.{n}"
            elif within == "section":
                number = f"{section}.{n}"
            else:
                number = str(n)
            head = text[m.end():m.end() + 300]
            lab = re.match(r"\s*\\label\{([^}]*)\}", head)
            out.append(PaperResult(name, number, lab.group(1) if lab else "", text.count("\n", 0, m.start()) + 1))
    return out


def load_paper_results() -> list[PaperResult]:
    """``orbitlib/paper/data/paper_results.csv``: the results of ``paper.tex`` (:func:`results_from_tex`).

    Returns
    -------
    list of PaperResult
        The rows of the file, in its order.
    """
    text = resources.files("orbitlib.paper").joinpath("data/paper_results.csv").read_text()
    return [PaperResult(r["kind"], r["number"], r["label"], int(r["line"])) for r in csv.DictReader(text.splitlines())]


_KINDS = "Theorem|Lemma|Proposition|Definition|Remark|Problem|Corollary|Thm\\.|Prop\\.|Lem\\.|Def\\.|Rem\\."
_NUM = r"(?:[IVX]+\.\d+|[A-Z]\.\d+|\d+(?:\.\d+)*)"
_NAMED = re.compile(rf"\b(?P<kind>{_KINDS})(?P<plural>s?)~?\s+(?P<nums>{_NUM}(?:\s*(?:[-–]|,|and)\s*{_NUM})*)")


def _expand(nums: str) -> list[str]:
    out = []
    for part in re.split(r"\s*(?:,|and)\s*", nums):
        rng = re.fullmatch(r"(\d+)\s*[-–]\s*(\d+)", part)
        if rng:
            out += [str(k) for k in range(int(rng.group(1)), int(rng.group(2)) + 1)]
        elif part:
            out += [p for p in re.split(r"\s*[-–]\s*", part) if p]
    return out


def named_results(text: str) -> list[tuple[str, str]]:
    """Every ``(kind, number)`` that ``text`` names (``"Theorems 1-2"`` gives two, ``"Prop. 2"`` a Proposition).

    Parameters
    ----------
    text : str
        Text that names results (the book's Markdown, a docstring).

    Returns
    -------
    list of tuple of str
        ``(kind, number)`` per named result, in order, abbreviations expanded (:data:`ABBREVIATIONS`).
    """
    out = []
    for m in _NAMED.finditer(text):
        kind = ABBREVIATIONS.get(m.group("kind"), m.group("kind"))
        out += [(kind, n) for n in _expand(m.group("nums"))]
    return out
