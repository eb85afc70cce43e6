"""The paper's own numbering of its results (lemmas, propositions, theorems, ...), as its LaTeX source produces it.

The book and the library name results the way the paper prints them. :func:`results_from_tex` replays what LaTeX
does with the counters of ``paper.tex``: the ``\\newtheorem`` declarations (own counter, a shared one
``\\newtheorem{lemma}[theorem]{Lemma}``, or one numbered within sections ``\\newtheorem{x}{X}[section]``), the
sections, ``\\appendices``, ``\\setcounter{x}{0}`` and ``\\renewcommand{\\thex}{\\Roman{section}.\\arabic{x}}``. In
``paper.tex`` every environment has its own counter through the body (Lemma 1-7, Proposition 1-3, Theorem 1-3, ...),
and Appendix A numbers them I.1, I.2, ... . Where the number depends on the document class (the ``\\AtAppendix``
hooks of ``apptools`` with IEEEtran's ``\\appendices``, in Appendix B) the number is left empty and the result is to
be named by its label. ``data/paper_results.csv`` holds the result for ``paper.tex``; ``tests/paper/test_paper_numbering.py``
checks it against the source and every result named in the book against it.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, fields
from importlib import resources

__all__ = ["PaperResult", "PaperEquation", "PaperFloat", "results_from_tex", "equations_from_tex", "floats_from_tex",
           "load_paper_results", "load_paper_equations", "load_paper_floats", "equation_numbers", "named_results",
           "named_floats", "ABBREVIATIONS"]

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


def _load(name: str, cls) -> list:
    """The rows of ``orbitlib/paper/data/<name>`` as ``cls`` (its fields are the file's columns; ``line`` an int)."""
    text = resources.files("orbitlib.paper").joinpath(f"data/{name}").read_text()
    return [cls(**{f.name: int(r[f.name]) if f.name == "line" else r[f.name] for f in fields(cls)})
            for r in csv.DictReader(text.splitlines())]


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


@dataclass(frozen=True)
class PaperEquation:
    """One numbered display of the paper: its number as printed (``"11"``, ``"4a"``, ``"I.3"``), label, line."""

    number: str
    label: str
    line: int


_DISPLAY = re.compile(r"\\begin\{(?P<env>equation|align|gather|multline|flalign|subequations)\}"
                      r"|\\end\{subequations\}"
                      r"|\\section\*?\{|\\appendices\b"
                      r"|\\setcounter\{equation\}\{0\}"
                      r"|\\renewcommand\{\\theequation\}\{\\Roman\{section\}\.\\arabic\{equation\}\}")
_LABEL = re.compile(r"\\label\{([^}]*)\}")


def _rows(body: str) -> list[str]:
    """The rows of an ``align``/``gather`` body: split at ``\\\\`` outside braces and nested environments."""
    rows, depth, start, i = [], 0, 0, 0
    while i < len(body):
        if body.startswith("\\begin{", i):
            depth += 1
        elif body.startswith("\\end{", i):
            depth -= 1
        elif body[i] == "{" and (i == 0 or body[i - 1] != "\\"):
            depth += 1
        elif body[i] == "}" and (i == 0 or body[i - 1] != "\\"):
            depth -= 1
        elif body.startswith("\\\\", i) and depth == 0:
            rows.append(body[start:i])
            start = i + 2
            i += 2
            continue
        i += 1
    last = body[start:]
    if last.strip() or not rows:  # a final \\ before \end adds no row
        rows.append(last)
    return rows


def equations_from_tex(text: str) -> list[PaperEquation]:
    """Every numbered display of a LaTeX source (amsmath), in order, with the number LaTeX gives it.

    ``equation`` and ``multline`` take one number, ``align``/``gather``/``flalign`` one per row not marked
    ``\\nonumber``/``\\notag``; ``subequations`` takes one number ``N`` (its label's) and numbers its rows ``Na``,
    ``Nb``, ...; ``\\setcounter{equation}{0}`` and ``\\renewcommand{\\theequation}{\\Roman{section}.\\arabic{equation}}``
    (the paper's appendices) give ``I.1``, ``I.2``, ... .

    Parameters
    ----------
    text : str
        The LaTeX source (comments are ignored).

    Returns
    -------
    list of PaperEquation
        One per numbered row (a subequations block also gives one entry for its own label), in source order.
    """
    text = _strip_comments(text)
    out: list[PaperEquation] = []
    counter, section, roman = 0, 0, False
    sub: tuple[int, int] | None = None  # (number of the block, rows so far) inside subequations

    def number(k: int) -> str:
        return f"{_roman(section)}.{k}" if roman else str(k)

    pos = 0
    for m in _DISPLAY.finditer(text):
        if m.start() < pos:
            continue  # inside a display already read
        g, line = m.group(0), text.count("\n", 0, m.start()) + 1
        if g.startswith("\\section"):
            section += 0 if g.startswith("\\section*") else 1
        elif g == "\\appendices":
            section = 0
        elif g.startswith("\\setcounter"):
            counter = 0
        elif g.startswith("\\renewcommand"):
            roman = True
        elif g == "\\end{subequations}":
            sub = None
        elif m.group("env") == "subequations":
            counter += 1
            sub = (counter, 0)
            lab = re.match(r"\s*\\label\{([^}]*)\}", text[m.end():m.end() + 200])
            out.append(PaperEquation(number(counter), lab.group(1) if lab else "", line))
        else:
            env = m.group("env")
            end = text.index(f"\\end{{{env}}}", m.end())
            body, pos = text[m.end():end], end
            rows = [body] if env in ("equation", "multline") else _rows(body)
            for row in rows:
                if re.search(r"\\(nonumber|notag)\b", row):
                    continue
                labels = _LABEL.findall(row)
                if sub is not None:
                    sub = (sub[0], sub[1] + 1)
                    num = number(sub[0]) + "abcdefghijklmnopqrstuvwxyz"[sub[1] - 1]
                else:
                    counter += 1
                    num = number(counter)
                out.append(PaperEquation(num, labels[0] if labels else "", line))
    return out


def load_paper_equations() -> list[PaperEquation]:
    """``orbitlib/paper/data/paper_equations.csv``: the numbered displays of ``paper.tex`` (:func:`equations_from_tex`).

    Returns
    -------
    list of PaperEquation
        The rows of the file, in its order.
    """
    return _load("paper_equations.csv", PaperEquation)


def equation_numbers() -> dict[str, str]:
    """Short label (without its ``eqn:``/``ineq:`` prefix) -> the printed number, for every labelled display.

    Returns
    -------
    dict
        E.g. ``{"p1Riccati": "11", ...}``.
    """
    return {e.label.split(":", 1)[-1]: e.number for e in load_paper_equations() if e.label}


@dataclass(frozen=True)
class PaperFloat:
    """One figure or table of the paper: kind (``"Figure"``, ``"Table"``), its number as printed, label, line."""

    kind: str
    number: str
    label: str
    line: int


_FLOAT = re.compile(r"\\begin\{(?P<env>figure|table)\*?\}")


def floats_from_tex(text: str) -> list[PaperFloat]:
    """Every figure and table of a LaTeX source with the number LaTeX gives it: each kind counted in source order.

    Where a float appears on the page does not change its number; ``paper.tex`` numbers its figures 1-6 in the order
    of its ``figure`` environments (Fig. 1 the schematic M(eps), Figs. 2-3 the mass-spring, Figs. 4-5 the satellite,
    Fig. 6 the bump function of Appendix C) and its tables 1-2.

    Parameters
    ----------
    text : str
        The LaTeX source (comments are ignored).

    Returns
    -------
    list of PaperFloat
        In source order.
    """
    text = _strip_comments(text)
    counts = {"figure": 0, "table": 0}
    out = []
    for m in _FLOAT.finditer(text):
        env = m.group("env")
        counts[env] += 1
        end = text.find(f"\\end{{{env}", m.end())
        lab = _LABEL.search(text, m.end(), end if end >= 0 else len(text))
        out.append(PaperFloat("Figure" if env == "figure" else "Table", str(counts[env]), lab.group(1) if lab else "",
                              text.count("\n", 0, m.start()) + 1))
    return out


def load_paper_floats() -> list[PaperFloat]:
    """``orbitlib/paper/data/paper_floats.csv``: the figures and tables of ``paper.tex`` (:func:`floats_from_tex`).

    Returns
    -------
    list of PaperFloat
        The rows of the file, in its order.
    """
    return _load("paper_floats.csv", PaperFloat)


_FLOAT_NAMED = re.compile(r"\b(?P<kind>Figs?\.|Figures?|Tables?)~?\s*(?P<nums>\d+(?:\s*(?:[-–]|,|and)\s*\d+)*)(?![\d.]\d)")


def named_floats(text: str) -> list[tuple[str, str]]:
    """Every ``(kind, number)`` of a figure or table that ``text`` names (``"Figs. 2-3"`` gives two).

    Parameters
    ----------
    text : str
        Text that names the paper's figures and tables.

    Returns
    -------
    list of tuple of str
        ``("Figure", "2")``, ``("Table", "1")``, ... in order.
    """
    out = []
    for m in _FLOAT_NAMED.finditer(text):
        kind = "Figure" if m.group("kind").startswith("Fig") else "Table"
        out += [(kind, n) for n in _expand(m.group("nums"))]
    return out


def load_paper_results() -> list[PaperResult]:
    """``orbitlib/paper/data/paper_results.csv``: the results of ``paper.tex`` (:func:`results_from_tex`).

    Returns
    -------
    list of PaperResult
        The rows of the file, in its order.
    """
    return _load("paper_results.csv", PaperResult)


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
