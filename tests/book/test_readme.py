"""The README's 20-line example runs as printed and gives a correct periodic Riccati solution."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[2] / "README.md"


def _snippet() -> str:
    m = re.search(r"<!-- README-EXAMPLE-START -->\n```python\n(.*?)```\n<!-- README-EXAMPLE-END -->",
                  README.read_text(), re.S)
    assert m, "README example block not found"
    return m.group(1)


def test_readme_example_is_at_most_20_lines():
    assert len([ln for ln in _snippet().splitlines() if ln.strip()]) <= 20


def test_readme_example_runs(capsys):
    ns: dict = {}
    exec(compile(_snippet(), "README.md", "exec"), ns)
    P, mono, report = ns["P"], ns["mono"], ns["report"]
    assert report.ok
    assert P.residual < 1e-8 and np.all(np.abs(P.closed_loop_multipliers) < 1)
    assert np.allclose(mono.multipliers.unstable * mono.multipliers.stable, 1.0)
    assert "M_Ham multipliers" in capsys.readouterr().out
