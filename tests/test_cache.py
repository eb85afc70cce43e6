"""The disk cache's key: code changes invalidate it, docstring and comment edits do not."""

from orbitlib.tools.cache import _code_fingerprint


def test_fingerprint_ignores_docstrings_and_comments_but_not_code():
    a = 'def f(x):\n    """Doc."""\n    return x + 1  # one\n'
    b = 'def f(x):\n    """Another doc, longer."""\n    # a comment\n    return x + 1\n'
    c = 'def f(x):\n    """Doc."""\n    return x + 2\n'
    assert _code_fingerprint(a) == _code_fingerprint(b)
    assert _code_fingerprint(a) != _code_fingerprint(c)
