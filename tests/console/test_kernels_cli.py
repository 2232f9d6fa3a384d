"""``python -m mechalab.services.console.kernels [PACKAGE ...]``: what it warms, and a bad name refused."""

from __future__ import annotations

import pytest

from mechalab.services.console import kernels


def test_an_unknown_package_exits_2_naming_it(capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernels, "warm_packages", lambda pkgs: pytest.fail(f"warmed {pkgs}"))
    with pytest.raises(SystemExit) as exc:
        kernels.main(["pkm", "bogus"])
    assert exc.value.code == 2 and "no kernels in bogus" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "expected"), [([], list(kernels.KERNEL_WARMERS.values())),
                                                (["robot_agent"], ["robot_agent"]),
                                                (["pkm", "manipulator"], ["pkm", "manipulator"])])
def test_it_warms_the_packages_named_else_all(argv: list[str], expected: list[str],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[list[str]] = []
    monkeypatch.setattr(kernels, "warm_packages", lambda pkgs: (asked.append(pkgs), ([], 0.0))[1])
    assert kernels.main(argv) == 0
    assert asked == [expected]
