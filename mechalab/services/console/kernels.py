"""The services' numba kernels compiled ahead of a run, once per checkout, one compiler at a time.

numba caches a compiled kernel beside its module (``__pycache__``) and recompiles it when its
source file changes. Compiled inside a starting service — ~11 s of CPU for the robots' kernels,
~12 s for the pkm's, ~30 s for the swarm's on a 2-core VM, beside the rest of the fleet starting —
a cold cache outlasted the launcher's wait for the services to go live, so ``lab up`` compiles
them first (:func:`warm_packages`, one process a package, at once) when a package's sources
changed since its last warm-up (:func:`kernel_stamp`). The same process then builds the package's
ahead-of-time extension from the kernels it compiled (:mod:`mechalab.protocol.compiled`: a live
service runs them from it and never imports numba — ~20 s more for the robots', ~10 s for the pkm's).

Every warm-up holds its package's lock (:func:`kernel_lock`, ``flock`` on a file beside the
cache): a second ``lab up``, or a test's fleet starting while the test suite warms the kernels up
front (``python -m mechalab.services.console.kernels``, what ``tests/suite.py`` runs before its
live tests), waits for the one compiling and then finds the cache warm instead of compiling the
same kernels beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from mechalab.protocol.compiled import extension_path, kernel_stamp

__all__ = ["KERNEL_WARMERS", "kernel_lock", "kernel_stamp", "warm_packages"]  # kernel_stamp: re-exported

SERVICES = Path(__file__).resolve().parents[1]
# service -> its package, which has a ``warm`` module (the swarm's: its kernels for any scenario's parameters)
KERNEL_WARMERS = {"robots": "robot_agent", "pkm": "pkm", "manipulator": "manipulator"}


def _stamp_path(pkg: str, services: Path | None = None) -> Path:
    return (services or SERVICES) / pkg / "__pycache__" / "kernels.stamp"


def _read_stamp(pkg: str) -> str | None:
    try:
        return _stamp_path(pkg).read_text()
    except OSError:
        return None


def _write_stamp(pkg: str, stamp: str) -> None:
    try:
        path = _stamp_path(pkg)
        path.parent.mkdir(exist_ok=True)
        path.write_text(stamp)
    except OSError:  # a read-only install: warmed again next time, nothing lost
        pass


def is_warm(pkg: str) -> bool:
    """numba's cache warmed and the ahead-of-time extension built for the sources as they are."""
    stamp = kernel_stamp(pkg)
    return _read_stamp(pkg) == stamp and extension_path(pkg, stamp).exists()


@contextlib.contextmanager
def kernel_lock(*pkgs: str, services: Path | None = None) -> Iterator[None]:
    """Hold the warm-up lock of each package (taken in name order: two holders never wait on each
    other). Where the lock file cannot be written (a read-only install) there is nothing to
    guard: numba cannot write its cache there either."""
    with contextlib.ExitStack() as stack:
        for pkg in sorted(set(pkgs)):
            path = _stamp_path(pkg, services).with_name("kernels.lock")
            try:
                path.parent.mkdir(exist_ok=True)
                f = stack.enter_context(path.open("a"))
            except OSError:
                continue
            fcntl.flock(f, fcntl.LOCK_EX)  # released when the file closes
        yield


def warm_packages(pkgs: list[str], beside: Callable[[], object] | None = None) -> tuple[list[str], float]:
    """Compile the kernels of the packages whose cache may be cold, one process each, at once;
    returns what failed and the seconds it took (~0 when every cache was warm). ``beside`` runs in
    this process while they compile (it would only wait for them)."""
    todo = [p for p in pkgs if not is_warm(p)]
    t0 = time.monotonic()
    failed: list[str] = []
    with kernel_lock(*todo), contextlib.ExitStack() as files:
        todo = [p for p in todo if not is_warm(p)]  # warmed by whoever held the lock before us
        # their output into files, not pipes: nobody reads a pipe while ``beside`` runs
        logs: dict[str, IO[bytes]] = {pkg: files.enter_context(tempfile.TemporaryFile()) for pkg in todo}
        procs = [(pkg, subprocess.Popen([sys.executable, "-m", "mechalab.protocol.compiled", pkg],
                                        stdout=logs[pkg], stderr=subprocess.STDOUT)) for pkg in todo]
        try:
            if beside is not None:
                beside()
            for pkg, proc in procs:
                if proc.wait() != 0:
                    logs[pkg].seek(0)
                    out = logs[pkg].read().decode(errors="replace").strip()[-500:]
                    failed.append(f"python -m mechalab.protocol.compiled {pkg} exited {proc.returncode}: {out}")
                else:
                    _write_stamp(pkg, kernel_stamp(pkg))
        finally:  # interrupted (Ctrl-C, an error): none of them outlives the caller
            for _, proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    return failed, time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mechalab.services.console.kernels",
                                 description=__doc__.splitlines()[0])
    names = ", ".join(KERNEL_WARMERS.values())
    ap.add_argument("packages", nargs="*", metavar="PACKAGE", help=f"of {names} (default: all)")
    args = ap.parse_args(argv)
    if unknown := sorted(set(args.packages) - set(KERNEL_WARMERS.values())):
        ap.error(f"no kernels in {', '.join(unknown)} (choose from {names})")
    failed, took = warm_packages(args.packages or list(KERNEL_WARMERS.values()))
    for f in failed:
        print(f, file=sys.stderr)
    print(f"kernels warm ({took:.0f} s)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
