"""The reproduction registry and report: well-formed, both verdicts consistent with their tolerances."""

import csv
import math
import re
from pathlib import Path

import pytest

from orbitlib.errors import InvalidSettingsError
from orbitlib.paper.registry import (STATUSES, PaperValue, ReproductionTolerance, load_registry, load_tolerances,
                                     reproduced_verdict, tolerance_for, verdict)
from orbitlib.paper.providers import PROVIDERS, Computed, group_key
from orbitlib.paper.report import REPORT_COLUMNS, build_report, group_summary, reproduced_summary, write_report


@pytest.fixture(scope="module")
def report():
    return build_report()


def test_registry_is_well_formed():
    reg = load_registry()
    ids = [r.id for r in reg]
    assert len(ids) == len(set(ids))
    assert all(r.tolerance > 0 and math.isfinite(r.paper_value) for r in reg)
    groups = {r.id.split(".")[0] for r in reg}
    assert {"ms", "sat", "t1", "t2", "fig5"} <= groups
    assert sum(r.id.startswith("t1.") for r in reg) == 36 and sum(r.id.startswith("t2.") for r in reg) == 24


def test_every_registry_entry_has_a_group_tolerance():
    tols = load_tolerances()
    for r in load_registry():
        tol = tolerance_for(r, tols)
        assert tol.absolute(r) > 0 and tol.reason
    bogus = PaperValue("zz.1", "g", "", "", 1.0, 0.1, None, "")
    with pytest.raises(InvalidSettingsError):
        tolerance_for(bogus, tols)


def test_match_rows_are_within_tolerance(report):
    assert report, "empty report"
    for row in report:
        assert row.status in STATUSES
        if row.status == "match":
            assert abs(row.computed_value - row.paper_value) <= row.tolerance, row
        if row.status == "differs":
            assert abs(row.computed_value - row.paper_value) > row.tolerance, row
            assert row.note, f"{row.id}: a differing row needs a note"


def test_reproduced_verdicts_are_backed_by_the_values(report):
    for row in report:
        if row.reproduced == "as stated":
            assert abs(row.computed_value - row.paper_value) <= row.reproduced_tolerance, row
        elif row.reproduced.startswith("under E"):
            assert abs(row.reproducing_value - row.paper_value) <= row.reproduced_tolerance, row
        else:
            assert row.reproduced == "unexplained" and "tried" in row.note, row


def test_a_curve_is_reproduced_only_as_a_whole(report):
    """The stated weights' Fig. 5 curve crosses the printed one at a few points: those do not count as reproduced."""
    fig5 = [r for r in report if r.id.startswith("fig5.")]
    crossings = [r for r in fig5 if r.status == "match"]
    assert crossings and all(r.reproduced == "under E7" for r in crossings)
    assert all("curve as a whole" in r.note for r in crossings)


def test_acceptance_counts_and_tables(report):
    rows = {r.id: r for r in report}
    rep = reproduced_summary(report)
    assert rep["unexplained"] == 0 and sum(rep.values()) == len(report)
    assert rows["ms.eig.large"].reproduced == "as stated" and rows["sat.P.00"].reproduced == "under E3"
    for q, tol in (("J_nonlinear", 1e-4), ("J_linear", 1e-3)):
        t1 = [r for r in report if r.id.startswith("t1.") and r.id.endswith(q)]
        assert len(t1) == 12 and all(r.reproduced == "under E6" and r.reproducing_rel_error <= tol for r in t1)
    assert "corrected ratio" in rows["t1.r09.ratio"].note
    groups = {g["group"]: g for g in group_summary(report)}
    assert groups["Table 2 (satellite)"]["under E"] == 24


def test_reproduced_verdict():
    assert reproduced_verdict(True, False, None) == "as stated"
    assert reproduced_verdict(False, True, "E6") == "under E6"
    assert reproduced_verdict(False, True, None) == "unexplained"
    assert reproduced_verdict(False, False, "E7") == "unexplained"


def test_a_number_no_setting_reproduces_is_unexplained_with_what_was_tried():
    reg = [PaperValue("t1.r01.J_linear", "Table 1 (mass-spring)", "", "", 100.0, 5e-5, None, "")]
    rows = build_report(reg, {"t1": lambda r: {"t1.r01.J_linear": Computed(90.0, "n", 95.0, "E6", "gain x 2")}})
    assert rows[0].reproduced == "unexplained" and "tried: gain x 2" in rows[0].note
    rows = build_report(reg, {"t1": lambda r: {"t1.r01.J_linear": Computed(90.0, "n", 100.05, "E6")}})
    assert rows[0].reproduced == "under E6" and rows[0].status == "differs"


def test_providers_answer_for_their_exact_group_only():
    """A provider runs for the ids whose first component is its key exactly (a key "t" catches neither "t1." nor
    "t2."), a group without a provider is "not-yet", and a provider returning another group's id is refused."""
    from orbitlib.errors import InvalidSettingsError

    assert group_key("t1.r01.J_linear") == "t1" and group_key("t10.r01") == "t10"
    assert set(PROVIDERS) == {"ms", "sat", "t1", "t2", "fig5"}
    reg = [PaperValue("t1.r01.J_linear", "g", "", "", 100.0, 5e-5, None, ""),
           PaperValue("t2.r01.J_linear", "g", "", "", 100.0, 5e-5, None, "")]
    calls = []
    rows = build_report(reg, {"t": lambda r: calls.append(r) or {}, "t2": lambda r: {}})
    assert not calls and [r.status for r in rows] == ["not-yet", "not-yet"]
    reg = [PaperValue("t1.r01.J_linear", "g", "", "", 100.0, 5e-5, None, "")]
    with pytest.raises(InvalidSettingsError, match="other groups"):
        build_report(reg, {"t1": lambda r: {"t2.r01.J_linear": Computed(1.0, "n")}})


def test_tolerance_kinds():
    entry = PaperValue("x.1", "g", "", "", -200.0, 5e-5, None, "")
    assert ReproductionTolerance("x.*", "relative", 1e-3, "number", "r").absolute(entry) == pytest.approx(0.2)
    assert ReproductionTolerance("x.*", "printed", None, "number", "r").absolute(entry) == 5e-5


def test_verdict():
    assert verdict(1.0, 1.04, 0.05) == ("match", pytest.approx(0.04))
    assert verdict(1.0, 1.06, 0.05)[0] == "differs"
    assert verdict(0.0, None, 0.05) == ("not-yet", None)


def test_written_report_has_the_documented_columns(tmp_path, report):
    path = write_report(tmp_path, report)
    with Path(path).open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0].keys()) == REPORT_COLUMNS and "reproduced" in REPORT_COLUMNS
    assert len(rows) == len(report)
    text = (tmp_path / "reproduction_summary.md").read_text()
    assert text.startswith("**") and "unexplained" in text.splitlines()[0]
    assert "| Table 1 (mass-spring) | 36 | 0 | 36 | E6 | 0 |" in text
    assert (tmp_path / "figures" / "reproduction_deviations.png").stat().st_size > 10_000


def test_the_book_sources_are_every_generated_file_the_pages_include(tmp_path, report):
    """``make book`` writes only the report and :func:`book_figures`: that must be every ``_generated/`` file a page of
    the book includes (a page that names another figure would otherwise render a broken image)."""
    from orbitlib.paper.figures import write_figures
    from orbitlib.reproduction import book_figures

    book = Path(__file__).resolve().parents[2] / "book"
    named = {m for page in book.glob("*.md") for m in re.findall(r"_generated/([\w./-]+\.\w+)", page.read_text())}
    assert "figures/fig6_bump.png" in named and "reproduction.csv" in named
    write_report(tmp_path, report)
    write_figures(tmp_path / "figures", book_figures(book))
    assert sorted(f for f in named if not (tmp_path / f).is_file()) == []


def test_the_book_figures_target_writes_only_what_the_pages_name(tmp_path, capsys):
    """``python -m orbitlib.reproduction book-figures``: the figures named by the book's pages (read next to the output
    folder), nothing else; several targets run in one process, each once."""
    from orbitlib.reproduction import main

    (tmp_path / "page.md").write_text("```{figure} _generated/figures/fig6_bump.png\n```\n"
                                      "![](_generated/figures/not_a_figure.png)\n")
    assert main(["book-figures", "book-figures", "--out", str(tmp_path / "_generated")]) == 0
    written = sorted(p.name for p in (tmp_path / "_generated" / "figures").iterdir())
    assert written == ["fig6_bump.png", "fig6_bump.svg"]
    assert capsys.readouterr().out.count("figure: ") == 2
