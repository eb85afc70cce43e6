"""The paper's own numbering wherever a result is named: in the book, the README, the notebooks and the library.

``orbitlib/paper/data/paper_results.csv`` is what ``paper.tex`` numbers (checked against the source when it is
available: ``$ORBITLIB_PAPER_TEX`` or ``/work/shared/paper/paper.tex``); every "Theorem 3", "Lemmas 5-7",
"Prop. I.1" in the sources must be one of its results, and a line that names results together with LaTeX labels
(a row of the reading guide) must pair them as the paper does.
"""

import json
import os
import re
from pathlib import Path

import pytest

from orbitlib.paper.numbering import load_paper_results, named_results, results_from_tex

ROOT = Path(__file__).resolve().parents[1]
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
                     *(ROOT / "tests").glob("*.py")]):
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
            named = {by_name.get(n) for n in named_results(line)} - {None, ""}
            if line.lstrip().startswith("|") and found and named and named != found:  # a row of the reading guide
                bad.append(f"{path}: {line[:90]!r} names {sorted(named)} but labels {sorted(found)}")
    assert not bad, "\n".join(bad)
