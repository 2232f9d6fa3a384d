"""The layering, as imports: ``protocol`` is the base every service stands on; a service's core
modules and node import ``protocol`` and their own service, never the console (the top layer: CLI,
launcher, recorder, figures) and never another service's node.  Read from the source with ``ast``
— every import, also those inside functions — so a lazy import cannot hide a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SERVICES = ("robot_agent", "localizer", "heli", "pkm", "manipulator")


def imports(path: Path) -> set[str]:
    """The absolute module names ``path`` imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``),
    without the ``mechalab.`` every one of the project's starts with."""
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return {m.removeprefix("mechalab.") for m in out}


def modules(package: str) -> list[Path]:
    return sorted((REPO / "mechalab" / package.replace(".", "/")).rglob("*.py"))


def test_the_layers_are_read_from_every_module() -> None:
    """The check sees real imports (it would pass vacuously on an empty walk); and every import of
    the project is nested under ``mechalab`` (no top-level ``protocol``/``services`` to collide with)."""
    seen = {m for p in modules("services.robot_agent") for m in imports(p)}
    assert "protocol.messages" in seen and "services.robot_agent.highlevel" in seen
    top = {str(p.relative_to(REPO)): sorted(m for m in _raw_imports(p) if m.split(".")[0] in ("protocol", "services"))
           for p in sorted(REPO.rglob("*.py")) if not {".venv", "build"} & set(p.parts)}
    assert not {k: v for k, v in top.items() if v}


def _raw_imports(path: Path) -> set[str]:
    """The module names ``path`` imports, as written."""
    tree = ast.parse(path.read_text(), str(path))
    return {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names} | {
        n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and n.level == 0}


def test_the_implementation_does_not_import_the_public_api_module() -> None:
    """``mechalab/__init__`` re-exports from protocol and services; they never import it back (a
    service would then load the console's client, and the package a cycle)."""
    bad = {str(p.relative_to(REPO)) for pkg in ("protocol", "services") for p in modules(pkg)
           if "mechalab" in _raw_imports(p) or "mechalab.controllers" in _raw_imports(p)}
    assert not bad, bad


def test_protocol_imports_no_service() -> None:
    bad = {str(p.relative_to(REPO)): sorted(m for m in imports(p) if m.split(".")[0] == "services")
           for p in modules("protocol")}
    assert not {k: v for k, v in bad.items() if v}


@pytest.mark.parametrize("service", SERVICES)
def test_a_service_imports_neither_the_console_nor_another_services_node(service: str) -> None:
    bad: dict[str, list[str]] = {}
    for p in modules(f"services.{service}"):
        wrong = []
        for m in imports(p):
            parts = m.split(".")
            if parts[0] != "services" or len(parts) < 2:
                continue
            console = parts[1] == "console"
            others_node = parts[1] != service and len(parts) > 2 and parts[2] == "node"
            if console or others_node:
                wrong.append(m)
        if wrong:
            bad[str(p.relative_to(REPO))] = sorted(wrong)
    assert not bad, f"layer violations: {bad}"
