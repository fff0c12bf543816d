"""The console script offers ``exorehab backup`` and ``exorehab restore``.

Fails until ``app/cli.py`` calls ``app.server.backup.register(sub)``.
"""

from __future__ import annotations

import pytest

from app.cli import main


@pytest.mark.parametrize("command", ["backup", "restore"])
def test_the_console_script_has_the_command(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0, capsys.readouterr().err
    assert "--out" in capsys.readouterr().out or command == "restore"
