"""The paper's own numbering wherever a result is named: in the book, the README, the notebooks and the library.

``orbitlib/paper/data/paper_results.csv`` is what ``paper.tex`` numbers (checked against the source when it is
available: ``$ORBITLIB_PAPER_TEX`` or ``/work/shared/paper/paper.tex``); every "Theorem 3", "Lemmas 5-7",
"Prop. I.1" in the sources must be one of its results, and a line that names results together with LaTeX labels
(a row of the reading guide) must pair them as the paper does. Equations likewise: ``data/paper_equations.csv``
is what amsmath numbers in ``paper.tex``, and every equation the sources name by its label carries the printed number
beside it, as ``eq. (11) [p1Riccati]`` (or, in a row of the reading guide, the number on the label's line).
"""

import json
import os
import re
from pathlib import Path

import pytest

from orbitlib.paper.numbering import (equation_numbers, equations_from_tex, floats_from_tex, load_paper_equations,
                                      load_paper_floats, load_paper_results, named_floats, named_results,
                                      results_from_tex)

ROOT = Path(__file__).resolve().parents[2]
PAPER_TEX = Path(os.environ.get("ORBITLIB_PAPER_TEX", "/work/shared/paper/paper.tex"))
RESULT_LABEL = re.compile(r"`((?:lemma|thm|prop|fact|dfn|prblm|rem):[\w-]+)`")


def _sources() -> dict[str, str]:
    out = {"README.md": (ROOT / "README.md").read_text()}
    for p in sorted((ROOT / "book").glob("*.md")):
        out[p.relative_to(ROOT).as_posix()] = p.read_text()
    for p in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(p.read_text())["cells"]
        text = "\n".join("".join(c["source"]) for c in cells)
        captions = [c.get("metadata", {}).get("mystnb", {}).get("figure", {}).get("caption", "") for c in cells]
        out[p.relative_to(ROOT).as_posix()] = text + "\n" + "\n".join(captions)
    for p in sorted([*(ROOT / "orbitlib").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"),
                     *(ROOT / "tests").rglob("*.py")]):
        if p.name != "test_paper_numbering.py":
            text = p.read_text()
            # adjacent string literals joined, so that a name split across two lines of a message is seen whole
            out[p.relative_to(ROOT).as_posix()] = text + "\n" + re.sub(r"([\"'])\s*\n\s*[rbf]*\1", "", text)
    return out


def test_the_numbering_data_is_what_paper_tex_numbers():
    if not PAPER_TEX.is_file():
        pytest.skip(f"paper.tex not found at {PAPER_TEX} (set ORBITLIB_PAPER_TEX)")
    assert results_from_tex(PAPER_TEX.read_text()) == load_paper_results()


def test_latex_counters_are_replayed():
    """Own counters, a shared counter, numbering within sections and the appendix's \\Roman{section}."""
    tex = r"""\newtheorem{theorem}{Theorem}
\newtheorem{lemma}[theorem]{Lemma}
\newtheorem{remark}{Remark}[section]
\begin{document}
\section{A} \begin{lemma}\label{l1} \end{lemma} \begin{theorem} \end{theorem} \begin{remark} \end{remark}
\section*{B} \section{C} \begin{remark}\label{r2} \end{remark} % \begin{theorem} in a comment
\appendices
\section{D} \setcounter{theorem}{0} \renewcommand{\thetheorem}{\Roman{section}.\arabic{theorem}}
\begin{theorem}\label{tA}\end{theorem}"""
    got = [(r.kind, r.number, r.label) for r in results_from_tex(tex)]
    assert got == [("Lemma", "1", "l1"), ("Theorem", "2", ""), ("Remark", "1.1", ""), ("Remark", "2.1", "r2"),
                   ("Theorem", "I.1", "tA")]


def test_named_results_are_parsed():
    assert named_results("Theorems 1–2 and Lemmas 5, 7; Prop. I.1; Lemma 1 (i); Thm. 3") == [
        ("Theorem", "1"), ("Theorem", "2"), ("Lemma", "5"), ("Lemma", "7"), ("Proposition", "I.1"), ("Lemma", "1"),
        ("Theorem", "3")]


def test_every_named_result_is_the_papers():
    known = {(r.kind, r.number) for r in load_paper_results() if r.number}
    bad = [f"{path}: {kind} {num}" for path, text in _sources().items() for kind, num in named_results(text)
           if (kind, num) not in known]
    assert not bad, "results named with numbers the paper does not give them:\n" + "\n".join(sorted(set(bad)))


def test_names_and_labels_on_one_line_agree_with_the_paper():
    results = load_paper_results()
    by_name = {(r.kind, r.number): r.label for r in results if r.number}
    labels = {r.label for r in results if r.label}
    bad = []
    for path, text in _sources().items():
        for line in text.splitlines():
            found = set(RESULT_LABEL.findall(line))
            bad += [f"{path}: unknown label {lab}" for lab in found - labels]
            names = named_results(line)
            named = {by_name.get(n) for n in names} - {None, ""}
            if line.lstrip().startswith("|") and found and names and (found - named or (named and named != found)):
                # a row of the reading guide: its labels are those of the results it names (an unlabelled result
                # such as Lemma 5 has none, so a label beside it alone is someone else's)
                bad.append(f"{path}: {line[:90]!r} names {sorted(named)} but labels {sorted(found)}")
    assert not bad, "\n".join(bad)


def test_the_equation_data_is_what_paper_tex_numbers():
    if not PAPER_TEX.is_file():
        pytest.skip(f"paper.tex not found at {PAPER_TEX} (set ORBITLIB_PAPER_TEX)")
    assert equations_from_tex(PAPER_TEX.read_text()) == load_paper_equations()


def test_equation_counters_are_replayed():
    """equation, align rows (\\nonumber, \\\\ inside braces and nested environments), multline, subequations and the
    appendix's Roman numbering."""
    tex = r"""\section{A}
\begin{equation}\label{eqn:a} x \end{equation}
\begin{align} a &= \bmat{1 \\ 2} \label{eqn:b}\\ b &= c \nonumber\\ d &= \begin{cases} 1 \\ 2 \end{cases}\label{eqn:c}
\end{align}
\begin{align*} y \\ z \end{align*}
\begin{subequations}\label{eqn:s}\begin{align} e \\ f \label{eqn:s2} \end{align}\end{subequations}
\begin{multline} g \\ h \label{eqn:m} \end{multline}
\appendices
\section{B} \setcounter{equation}{0} \renewcommand{\theequation}{\Roman{section}.\arabic{equation}}
\begin{equation} i \label{eqn:i} \end{equation}"""
    got = [(e.number, e.label) for e in equations_from_tex(tex)]
    assert got == [("1", "eqn:a"), ("2", "eqn:b"), ("3", "eqn:c"), ("4", "eqn:s"), ("4a", ""), ("4b", "eqn:s2"),
                   ("5", "eqn:m"), ("I.1", "eqn:i")]


def _covers(line: str, number: str) -> bool:
    """Whether ``line`` writes ``(number)`` or a range ``(a)–(b)`` of plain numbers that contains it."""
    if f"({number})" in line:
        return True
    return number.isdigit() and any(int(a) <= int(number) <= int(b)
                                    for a, b in re.findall(r"\((\d+)\)\s*[-–]\s*\((\d+)\)", line))


def _unnumbered_equations(sources: dict) -> list[str]:
    """Every place in ``sources`` (path -> text) that names an equation by its label without the paper's number."""
    numbers = equation_numbers()
    label = "|".join(re.escape(k) for k in sorted(numbers, key=len, reverse=True))
    ref = re.compile(rf"(?<![\w:\"-])(?P<full>(?:eqn|ineq):)?(?P<L>{label})(?![\w-])")
    bad = []
    for path, text in sources.items():
        for m in ref.finditer(text):
            n = numbers[m.group("L")]
            before = text[max(0, m.start() - 40):m.start()]
            end = text.find("\n", m.end())
            line = text[text.rfind("\n", 0, m.start()) + 1:end if end >= 0 else len(text)]
            ok = (before.endswith(f"({n}) [") or before.endswith(f"\\tag{{{n} [")
                  or (m.group("full") and before.endswith("`") and _covers(line, n)))
            if not ok:
                bad.append(f"{path}: {text[max(0, m.start() - 30):m.end() + 5]!r} (the paper's number: {n})")
    return bad


def test_every_equation_named_by_its_label_carries_the_papers_number():
    bad = _unnumbered_equations(_sources())
    assert not bad, "equations named without the paper's number, or with another one:\n" + "\n".join(bad)


def test_an_equation_without_its_number_or_with_another_is_caught():
    numbers = equation_numbers()
    assert numbers["p1Riccati"] == "11" and numbers["nhim_contraction_appdx"] == "II.2"
    sources = {"right": "eq. (11) [p1Riccati], ineq. (II.2) [nhim_contraction_appdx], $$x \\tag{7 [hamiltoniansys]}$$",
               "row": "| eq. (8)–(9) | `eqn:lin_hamiltoniansys_new` |",
               "wrong": "eq. (12) [p1Riccati]", "bare": "eq. (p1Riccati)", "row-wrong": "| eq. (10) | `eqn:p1Riccati` |",
               "code": 'ca.Function("closed_loop", ...)'}
    assert [b.split(":")[0] for b in _unnumbered_equations(sources)] == ["wrong", "bare", "row-wrong"]


def test_the_float_data_is_what_paper_tex_numbers():
    if not PAPER_TEX.is_file():
        pytest.skip(f"paper.tex not found at {PAPER_TEX} (set ORBITLIB_PAPER_TEX)")
    assert floats_from_tex(PAPER_TEX.read_text()) == load_paper_floats()


def test_floats_are_numbered_in_source_order():
    tex = r"""\begin{figure}\caption{a}\label{fig:a}\end{figure} \begin{table}\label{tab:x}\end{table}
% \begin{figure} in a comment
\appendices \begin{figure*}\label{fig:b}\end{figure*}"""
    got = [(f.kind, f.number, f.label) for f in floats_from_tex(tex)]
    assert got == [("Figure", "1", "fig:a"), ("Table", "1", "tab:x"), ("Figure", "2", "fig:b")]
    assert named_floats("Figs. 2–3, Table 1 and Fig. 6.") == [("Figure", "2"), ("Figure", "3"), ("Table", "1"),
                                                              ("Figure", "6")]


FLOAT_LABEL = re.compile(r"`((?:fig|tab):[\w-]+)`")


def test_every_named_figure_and_table_is_the_papers():
    floats = load_paper_floats()
    known = {(f.kind, f.number) for f in floats}
    by_name = {(f.kind, f.number): f.label for f in floats}
    bad = []
    for path, text in _sources().items():
        bad += [f"{path}: {kind} {num}" for kind, num in named_floats(text) if (kind, num) not in known]
        for line in text.splitlines():
            found = set(FLOAT_LABEL.findall(line))
            named = {by_name.get(n) for n in named_floats(line)} - {None}
            if line.lstrip().startswith("|") and found - named:  # a row of the reading guide
                bad.append(f"{path}: {line[:90]!r} names {sorted(named)} but labels {sorted(found)}")
    assert not bad, "figures and tables named as the paper does not number them:\n" + "\n".join(sorted(set(bad)))
