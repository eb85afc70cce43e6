"""The book's sources are consistent: the TOC includes every notebook, the reading guide names real functions."""

import importlib
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
BOOK = ROOT / "book"


def _toc_files():
    toc = yaml.safe_load((BOOK / "_toc.yml").read_text())
    files = [toc["root"]]
    for part in toc.get("parts", []):
        files += [c["file"] for c in part["chapters"]]
    return files


def test_every_notebook_is_in_the_toc_and_every_toc_file_exists():
    files = _toc_files()
    for nb in (ROOT / "notebooks").glob("*.ipynb"):
        assert f"notebooks/{nb.stem}" in files, f"{nb.name} is not in book/_toc.yml"
    for f in files:  # book/notebooks/ holds the executed copies of notebooks/ (written by `make notebooks`)
        source = ROOT / f"{f}.ipynb" if f.startswith("notebooks/") else BOOK / f"{f}.md"
        assert source.exists(), f


def _resolve(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def test_reading_guide_names_existing_functions_and_only_planned_ones_are_missing():
    text = (BOOK / "reading_guide.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("|") and "orbitlib" in ln]
    assert len(rows) > 20
    for row in rows:
        names = re.findall(r"`(orbitlib(?:\.\w+)+)`", row)
        planned = "planned:" in row
        for name in names:
            if planned and f"planned: `{name}`" in row:
                assert not _resolve(name), f"{name} exists now: update the reading guide"
            else:
                assert _resolve(name), f"reading guide names {name}, which does not exist"


def test_bibliography_has_the_cited_works():
    bib = (BOOK / "references.bib").read_text()
    for key in re.findall(r"\{cite:[pt]\}`([^`]+)`", "".join(p.read_text() for p in BOOK.glob("*.md"))):
        for k in key.split(","):
            assert f"{{{k.strip()}," in bib, k


def test_page_titles_have_no_math():
    """Titles appear in every page's navigation, where MathJax runs only if the page has math of its own: TeX in a
    title shows raw on the others (the browser check caught it on the API page)."""
    import json

    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        title = next(line for c in cells if c["cell_type"] == "markdown"
                     for line in "".join(c["source"]).splitlines() if line.startswith("# "))
        assert "$" not in title, f"{nb.name}: {title}"
    for md in sorted(BOOK.glob("*.md")):
        title = next((line for line in md.read_text().splitlines() if line.startswith("# ")), "")
        assert "$" not in title, f"{md.name}: {title}"
