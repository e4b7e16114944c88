"""The gcs command line refuses bad input with one line and a non-zero code."""

from __future__ import annotations

import pytest

from gcs.cli import main


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--connect", "tcp:127.0.0.1:5760"], "udpin://HOST:PORT"),
        (["--connect", "udpin://127.0.0.1:notaport"], "not a number"),
        (["--port", "70000"], "0..65535"),
        (["demo", "--speed", "-2"], "positive"),
    ],
)
def test_bad_input_is_one_line_on_stderr(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and needle in err and err.startswith("gcs: error:")
