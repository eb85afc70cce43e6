"""Progress that reads well in a log: one line per finished item off a terminal, a redrawn bar on one."""

import io

from orbitlib.tools.progress import is_terminal, progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_one_line_per_item_and_no_carriage_returns():
    log = io.StringIO()
    assert list(progress(range(3), desc="rows", stream=log)) == [0, 1, 2]
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 3
    assert lines[0].startswith("rows: 1/3 done") and lines[-1].startswith("rows: 3/3 done")


def test_a_generator_without_length_and_a_disabled_report():
    log = io.StringIO()
    assert list(progress((i for i in range(2)), desc="x", stream=log)) == [0, 1]
    assert log.getvalue().splitlines()[-1].startswith("x: 2 done")
    quiet = io.StringIO()
    assert list(progress(range(4), enabled=False, stream=quiet)) == [0, 1, 2, 3] and quiet.getvalue() == ""


def test_on_a_terminal_a_redrawn_bar():
    tty = _Terminal()
    assert is_terminal(tty) and not is_terminal(io.StringIO()) and not is_terminal(object())
    assert list(progress(range(3), desc="bar", stream=tty)) == [0, 1, 2]
    assert "\r" in tty.getvalue()  # tqdm redraws in place
