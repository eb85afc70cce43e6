"""The reproduction registry and report: well-formed, and every `match` row within its tolerance."""

import csv
import math
from pathlib import Path

import pytest

from orbitlib.paper.registry import STATUSES, load_registry, verdict
from orbitlib.paper.report import REPORT_COLUMNS, build_report, write_report


@pytest.fixture(scope="module")
def report():
    return build_report()


def test_registry_is_well_formed():
    reg = load_registry()
    ids = [r.id for r in reg]
    assert len(ids) == len(set(ids))
    assert all(r.tolerance > 0 and math.isfinite(r.paper_value) for r in reg)
    groups = {r.id.split(".")[0] for r in reg}
    assert {"ms", "sat", "t1", "t2", "fig6"} <= groups
    assert sum(r.id.startswith("t1.") for r in reg) == 36 and sum(r.id.startswith("t2.") for r in reg) == 24


def test_match_rows_are_within_tolerance(report):
    assert report, "empty report"
    for row in report:
        assert row.status in STATUSES
        if row.status == "match":
            assert abs(row.computed_value - row.paper_value) <= row.tolerance, row
        if row.status == "differs":
            assert abs(row.computed_value - row.paper_value) > row.tolerance, row
            assert row.note, f"{row.id}: a differing row needs a note"


def test_core_acceptance_rows(report):
    rows = {r.id: r for r in report}
    assert rows["ms.eig.large"].status == "match" and rows["ms.eig.small"].status == "match"
    assert all(rows[f"ms.monodromy.{i}{j}"].status == "match" for i in range(4) for j in range(4))
    # the satellite P: whatever it is, the report says so with the reproducing setting
    for ij in ("00", "01", "10", "11"):
        assert rows[f"sat.P.{ij}"].status in ("match", "differs")
        assert "scipy ARE" in rows[f"sat.P.{ij}"].note


def test_verdict():
    assert verdict(1.0, 1.04, 0.05) == ("match", pytest.approx(0.04))
    assert verdict(1.0, 1.06, 0.05)[0] == "differs"
    assert verdict(0.0, None, 0.05) == ("not-yet", None)


def test_written_report_has_the_documented_columns(tmp_path, report):
    path = write_report(tmp_path, report)
    with Path(path).open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0].keys()) == REPORT_COLUMNS
    assert len(rows) == len(report)
    assert (tmp_path / "reproduction_summary.md").read_text().startswith("**")
