"""The files a research companion is expected to carry: a licence matching pyproject.toml and a citation file."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]


def test_license_matches_pyproject():
    licence = (ROOT / "LICENSE").read_text()
    declared = re.search(r'license = \{ text = "([^"]+)" \}', (ROOT / "pyproject.toml").read_text()).group(1)
    assert declared == "MIT" and licence.startswith("MIT License")


def test_citation_file_cites_the_paper_and_this_software():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software" and cff["license"] == "MIT"
    paper = cff["preferred-citation"]
    assert "Symplectic Geometry Approach" in paper["title"]
    assert [a["family-names"] for a in paper["authors"]] == ["Beck", "Sakamoto"]
    version = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), flags=re.M).group(1)
    assert cff["version"] == version


def test_no_notes_that_refer_to_the_issue_tracker():
    pattern = re.compile(r"\bissue\s*#?\d+|see the issue tracker|later stage \(see", re.I)
    for path in list((ROOT / "orbitlib").rglob("*.py")) + list((ROOT / "tests").rglob("*.py")) + \
            list((ROOT / "book").glob("*.md")) + list((ROOT / "notebooks").glob("*.ipynb")):
        if path.name == "test_repository.py":
            continue
        hits = pattern.findall(path.read_text())
        assert not hits, f"{path.relative_to(ROOT)} refers to the tracker: {hits}"
