"""What ``robosmc`` says on the command line, checked (imported by the tests: ``tests`` is on
the path)."""

from __future__ import annotations


def one_line(capsys) -> str:
    """What the command wrote on stderr, checked to be one line and no traceback."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err
