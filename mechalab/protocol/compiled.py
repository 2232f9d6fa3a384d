"""Where a service's compiled kernels come from: numba's JIT, or an extension built ahead of time.

The kernels are written once, as ``@njit`` functions of this module's decorator. Offline (the
tests, ``lab sim``) it is numba's: compiled at the first call, cached beside the module. A live
service (``LAB_KERNELS=aot``, what compose.yaml gives every service) runs the same functions from
an extension module that numba.pycc built from them ahead of time, with the signatures its
package's warm-up called them with: the process then never imports numba, whose LLVM alone is
~70 MB of a service's RSS (mapped and relocated at import; issue 16 bounds a service at 150 MB).

``python -m mechalab.protocol.compiled <pkg>`` runs ``mechalab.services.<pkg>.warm`` under the JIT
(filling numba's cache) and then builds ``<pkg>/__pycache__/aot_<stamp>.so`` for the package's
sources as they are (:func:`kernel_stamp`); the launcher and the test suite run it when a
package's sources changed. A service asked for ``aot`` whose extension is missing or was built for
other sources runs on the JIT and says so in its log (it works, with numba's memory).

In an ``aot`` process a kernel the warm-up never called from Python is not in the extension; it
stays the plain Python function (the kernels call their helpers inside the extension) and warns
once if Python calls it — a warm-up that misses a live entry point shows in the log.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
import logging
import os
import sys
import sysconfig
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

__all__ = ["build_extension", "extension_path", "kernel_stamp", "kernels_mode", "njit"]

log = logging.getLogger(__name__)

SERVICES = Path(__file__).resolve().parents[1] / "services"
F = TypeVar("F", bound=Callable[..., Any])


def kernel_stamp(pkg: str, services: Path | None = None) -> str:
    """What a package's compiled kernels depend on: its sources (path, mtime, size — numba
    invalidates a cache entry by its file's stamp), numba's and Python's versions."""
    from importlib.metadata import version

    root = (services or SERVICES) / pkg
    h = hashlib.sha256(f"{version('numba')} {sys.version}".encode())
    for f in sorted(root.rglob("*.py")):
        st = f.stat()
        h.update(f"{f.relative_to(root)} {st.st_mtime_ns} {st.st_size}\n".encode())
    return h.hexdigest()


def extension_name(stamp: str) -> str:
    return f"aot_{stamp[:16]}"


def extension_path(pkg: str, stamp: str | None = None, services: Path | None = None) -> Path:
    """The extension built for ``pkg``'s sources as they are now (or for ``stamp``)."""
    stamp = stamp or kernel_stamp(pkg, services)
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return (services or SERVICES) / pkg / "__pycache__" / f"{extension_name(stamp)}{suffix}"


def kernels_mode(env: dict[str, str] | None = None) -> str:
    mode = (os.environ if env is None else env).get("LAB_KERNELS", "jit").strip().lower() or "jit"
    if mode not in ("jit", "aot"):
        from mechalab.protocol.errors import ConfigError

        raise ConfigError(f"LAB_KERNELS={mode!r} must be jit or aot")
    return mode


def _package(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 3 and parts[:2] == ["mechalab", "services"] else None


@functools.cache
def _extension(pkg: str) -> ModuleType | None:
    """The package's extension when this process runs ahead-of-time kernels and it is built."""
    if kernels_mode() != "aot":
        return None
    path = extension_path(pkg)
    if not path.exists():  # imported before the service sets its logging up: straight to its log
        print(f"kernels of {pkg}: no ahead-of-time extension built for these sources ({path.name}); "
              "running numba's JIT (python -m mechalab.services.console.kernels builds it)", file=sys.stderr)
        return None
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def export_name(func: Callable[..., Any]) -> str:
    """``firmware__board_substeps``: the module's last name and the function's."""
    return f"{func.__module__.rsplit('.', 1)[-1]}__{func.__name__}"


def _not_built(func: F) -> F:
    warned = False

    @functools.wraps(func)
    def call(*args: Any, **kwargs: Any) -> Any:
        nonlocal warned
        if not warned:
            warned = True
            log.warning("kernel %s.%s is not in the ahead-of-time extension (its warm-up never called "
                        "it): running it as Python", func.__module__, func.__name__)
        return func(*args, **kwargs)

    return call  # type: ignore[return-value]


def njit(*args: Any, **options: Any) -> Any:
    """``@njit(cache=True, ...)`` as numba's, or the function from the package's extension."""

    def decorate(func: F) -> F:
        pkg = _package(func.__module__)
        ext = _extension(pkg) if pkg is not None else None
        if ext is not None:
            built = getattr(ext, export_name(func), None)
            return built if built is not None else _not_built(func)
        import numba

        return numba.njit(**options)(func)  # type: ignore[no-any-return]

    if args and callable(args[0]):
        return decorate(args[0])
    return decorate


def _exportable(sig: Any) -> bool:
    """A signature Python can call: no literal argument, no omitted default (those come from a
    kernel typing a helper it calls, never from Python)."""
    from numba.core import types

    return not any(isinstance(a, types.Literal | types.Omitted) for a in sig.args)


def _one_signature(name: str, sigs: list[Any]) -> Any | None:
    """The one signature a kernel is exported with: its only one callable from Python, or — compiled
    for arrays that differ only in being read-only (a constant's view) — the one taking them
    read-only, which a writeable array unboxes into as well; None for a helper only kernels call."""
    from numba.core import types
    from numba.core.typing import signature

    def writeable(t: Any) -> Any:
        return t.copy(readonly=False) if isinstance(t, types.Array) else t

    sigs = [s for s in sigs if _exportable(s)]
    if not sigs:
        return None
    first = sigs[0]
    if any(len(s.args) != len(first.args) or s.return_type != first.return_type
           or [writeable(a) for a in s.args] != [writeable(a) for a in first.args] for s in sigs[1:]):
        raise RuntimeError(f"{name} was compiled for {len(sigs)} signatures: {[str(s) for s in sigs]}; "
                           "an extension exports one")
    args = [next((s.args[k] for s in sigs if isinstance(s.args[k], types.Array) and not s.args[k].mutable),
                 first.args[k]) for k in range(len(first.args))]
    return signature(first.return_type, *args)


def build_extension(pkg: str) -> Path:
    """Build ``pkg``'s extension from the kernels its warm-up compiled in this process: every
    dispatcher of ``mechalab.services.<pkg>.*`` called from Python is exported under
    :func:`export_name` with its signature (a kernel called with two that differ in more than
    read-only arrays would need a dispatcher the extension has not: refused)."""
    from llvmlite import binding
    from numba.core.registry import CPUDispatcher
    from numba.pycc import CC, compiler

    prefix = f"mechalab.services.{pkg}."
    entries: list[tuple[str, Any, Any]] = []
    for name, mod in sorted(sys.modules.items()):
        if not name.startswith(prefix) or mod is None:
            continue
        for d in vars(mod).values():
            if not isinstance(d, CPUDispatcher) or d.py_func.__module__ != name:
                continue
            sig = _one_signature(f"{name}.{d.py_func.__name__}", d.nopython_signatures)
            if sig is not None:
                entries.append((export_name(d.py_func), sig, d))
    models = {d.targetoptions.get("error_model", "python") for _, _, d in entries}
    if len(models) > 1:
        raise RuntimeError(f"{pkg}: kernels with different error models {sorted(models)}")
    model = models.pop() if models else "python"

    stamp = kernel_stamp(pkg)
    path = extension_path(pkg, stamp)
    cc = CC(extension_name(stamp))
    cc.output_dir = str(path.parent)
    cc.output_file = path.name
    cc.target_cpu = binding.get_host_cpu_name()  # as the JIT compiles them: this machine's
    for export, sig, d in entries:
        cc.export(export, sig)(d.py_func)

    base = compiler.Flags

    class Flags(base):  # type: ignore[misc, valid-type]
        """pycc compiles its entries with default flags; these kernels' error model is theirs."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.error_model = model

    compiler.Flags = Flags
    try:
        cc.compile()
    finally:
        compiler.Flags = base
    for old in path.parent.glob("aot_*"):  # extensions of older sources
        if old != path:
            old.unlink(missing_ok=True)
    return path


def main(argv: list[str] | None = None) -> int:
    import argparse
    import subprocess
    import time

    ap = argparse.ArgumentParser(prog="python -m mechalab.protocol.compiled", description=__doc__.splitlines()[0])
    ap.add_argument("package", help="a package of mechalab.services with a warm module (robot_agent, pkm)")
    args = ap.parse_args(argv)
    os.environ["LAB_KERNELS"] = "jit"  # the warm-up compiles what the extension is built from
    t0 = time.monotonic()
    # first into numba's cache, in a process of its own: a kernel compiled there types the helpers it
    # calls, and each keeps the signatures its callers gave it (literals, omitted defaults); here
    # the kernels then load from the cache, and only what Python calls has a signature to export
    warm = f"import importlib; importlib.import_module('mechalab.services.{args.package}.warm').warm()"
    subprocess.run([sys.executable, "-c", warm], check=True)
    importlib.import_module(f"mechalab.services.{args.package}.warm").warm()
    t1 = time.monotonic()
    path = build_extension(args.package)
    print(f"{args.package}: warm {t1 - t0:.1f} s, extension {path.name} {time.monotonic() - t1:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
