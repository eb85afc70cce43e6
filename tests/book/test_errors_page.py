"""The book's page of errors lists every typed error a user can meet."""

from pathlib import Path

from orbitlib import errors

PAGE = (Path(__file__).resolve().parents[2] / "book" / "errors.md").read_text()


def test_every_error_class_is_on_the_page_with_a_cause_and_a_remedy():
    rows = {ln.split("|")[1].strip().strip("`"): ln for ln in PAGE.splitlines() if ln.startswith("| `")}
    for name in errors.__all__:
        assert name in rows, f"{name} is not on book/errors.md"
        cells = [c.strip() for c in rows[name].split("|")[1:-1]]
        assert len(cells) == 3 and all(cells), f"{name}: cause and remedy missing"
