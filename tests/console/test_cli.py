"""The ``lab`` CLI: help, and a clear error for every bad input."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from services.console.cli import app
from tests.conftest import free_port

runner = CliRunner(env={"COLUMNS": "200", "TERMINAL_WIDTH": "200"})


def test_help_lists_the_commands() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in ("up", "status", "demo"):
        assert cmd in res.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["up", "--robots", "0"], "must be in [1, 254]"),
        (["up", "--robots", "x-y"], "is not N or N-M"),
        (["up", "--scenario", "/nonexistent.yaml"], "no such file"),
        (["up", "--only", "teleporter", "--port", "0"], "unknown service(s) ['teleporter']"),
        (["up", "--time-scale", "nope"], "Invalid value for '--time-scale'"),
    ],
)
def test_up_bad_input(args: list[str], needle: str) -> None:
    res = runner.invoke(app, args)
    assert res.exit_code != 0
    assert needle in res.output


def test_status_without_a_router_is_a_clear_error() -> None:
    res = runner.invoke(app, ["status", "--router", f"tcp/127.0.0.1:{free_port()}"])
    assert res.exit_code == 2
    assert "cannot open a Zenoh client session" in res.output
