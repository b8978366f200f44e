"""Running ``cdis`` in the test process, as a user's shell would."""

from __future__ import annotations

import pytest

from cdis_toolkit.cli import main


def run_cdis(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``cdis ARGS`` in-process; returns (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
    captured = capsys.readouterr()
    return int(exit_info.value.code or 0), captured.out, captured.err
