"""The notebook runner executes a notebook once per change of its inputs, and a failure leaves no copy behind."""

from __future__ import annotations

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from orbitlib.errors import NotebookError
from orbitlib.tools.notebooks import execute_notebook, execute_notebooks, notebook_key


def _write(path, code: str, text: str = "# A tiny notebook"):
    nbformat.write(new_notebook(cells=[new_markdown_cell(text), new_code_cell(code)]), str(path))


def test_runs_once_then_reuses_the_copy_and_reruns_when_the_code_changes(tmp_path):
    src, out = tmp_path / "tiny.ipynb", tmp_path / "out"
    _write(src, "from orbitlib.paper.style import OKABE_ITO\nprint(len(OKABE_ITO))")
    first = execute_notebook(src, out)
    assert first.executed and "8" in nbformat.read(first.output, 4).cells[1].outputs[0]["text"]
    assert not execute_notebook(src, out).executed
    _write(src, "from orbitlib.paper.style import OKABE_ITO\nprint(len(OKABE_ITO))", text="# New prose")
    prose = execute_notebook(src, out)
    copy = nbformat.read(prose.output, 4)
    assert not prose.executed and copy.cells[0].source == "# New prose" and copy.cells[1].outputs
    _write(src, "print(2 + 2)")
    assert execute_notebook(src, out).executed


def test_processes_asking_for_the_same_notebook_at_once_execute_it_once(tmp_path):
    """The tests and ``make book`` side by side: the first process executes the notebook, the other waits and reuses."""
    src, out, count = tmp_path / "tiny.ipynb", tmp_path / "out", tmp_path / "executions.txt"
    _write(src, f"import time\nopen({str(count)!r}, 'a').write('x')\ntime.sleep(1.0)")
    runs = execute_notebooks([src, src], out, jobs=2)  # two worker processes, both started before either finished
    assert count.read_text() == "x"
    assert sorted(r.executed for r in runs) == [False, True] and runs[0].key == runs[1].key


def test_the_key_follows_the_imported_orbitlib_code_only(tmp_path):
    a, b = tmp_path / "a.ipynb", tmp_path / "b.ipynb"
    _write(a, "import orbitlib.paper.style")
    _write(b, "import orbitlib.paper.style  ")
    assert notebook_key(a) != notebook_key(b)  # the code is part of the key
    _write(b, "import orbitlib.paper.style", text="other prose")
    assert notebook_key(a) == notebook_key(b)  # prose is not


def test_a_failing_notebook_raises_and_leaves_no_copy(tmp_path):
    good, bad, out = tmp_path / "good.ipynb", tmp_path / "bad.ipynb", tmp_path / "out"
    _write(good, "x = 1")
    _write(bad, "raise ValueError('the claim does not hold')")
    out.mkdir()
    (out / "bad.ipynb").write_text("a stale copy from an earlier run")
    with pytest.raises(NotebookError, match=r"(?s)bad.ipynb failed.*the claim does not hold"):
        execute_notebooks([good, bad], out, jobs=2)
    assert (out / "good.ipynb").exists() and not (out / "bad.ipynb").exists()


def test_an_error_output_without_a_failing_cell_fails(tmp_path):
    """A figure whose TeX matplotlib cannot parse fails in the display hook: the cell 'succeeds' and the figure is
    missing (or an error output is left). The runner refuses it too, and leaves no copy."""
    src, out = tmp_path / "figure.ipynb", tmp_path / "out"
    _write(src, "import matplotlib.pyplot as plt\nfig, ax = plt.subplots()\nax.set_ylabel(r'$|V_d - V_{\\mathscr L}|$')\n"
                "plt.show()")
    with pytest.raises(NotebookError, match=r"(?s)error outputs.*a figure did not render"):
        execute_notebook(src, out)
    assert not (out / "figure.ipynb").exists()


def test_a_kernel_that_dies_before_its_first_reply_is_started_again(tmp_path, monkeypatch):
    """Two kernels starting at once can race for a port: the kernel dies before replying, nothing of the notebook has
    run, and the runner starts it again (a bounded number of times); any other error is not retried."""
    import nbclient

    from orbitlib.tools import notebooks

    src, out = tmp_path / "tiny.ipynb", tmp_path / "out"
    _write(src, "print(1 + 1)")
    real, calls = nbclient.NotebookClient.execute, []

    def flaky(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("Kernel died before replying to kernel_info")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(nbclient.NotebookClient, "execute", flaky)
    run = execute_notebook(src, out, force=True)
    assert run.executed and len(calls) == 2 and "2" in nbformat.read(run.output, 4).cells[1].outputs[0]["text"]

    def always(self, *args, **kwargs):
        calls.append(1)
        raise RuntimeError("Kernel died before replying to kernel_info")

    calls.clear()
    monkeypatch.setattr(nbclient.NotebookClient, "execute", always)
    with pytest.raises(RuntimeError, match="Kernel died"):
        execute_notebook(src, out, force=True)
    assert len(calls) == notebooks.KERNEL_START_ATTEMPTS
