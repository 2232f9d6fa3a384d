"""The services' kernels from their ahead-of-time extension (``mechalab.protocol.compiled``): the
same bits as numba's JIT, in a process that never imports numba; one signature a kernel; a kernel
the extension lacks says so and still runs."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol.compiled import _not_built, _one_signature, export_name, extension_path, kernels_mode
from mechalab.protocol.errors import ConfigError
from mechalab.services.console.kernels import warm_packages

REPO = Path(__file__).resolve().parents[2]

_RUN = """
import json, sys
import numpy as np
from mechalab.protocol.scenario import load_scenario
from mechalab.services.robot_agent.sim import FleetSim
r = FleetSim(load_scenario(sys.argv[1])).run(float(sys.argv[2]))
np.savez(sys.argv[3], **{k: np.asarray(v) for k, v in r.trace.arrays().items()})
print(json.dumps({"numba": "numba" in sys.modules, "llvmlite": "llvmlite" in sys.modules}))
"""


def test_a_fleet_runs_its_kernels_from_the_extension_without_numba_bit_for_bit(tmp_path: Path) -> None:
    """The extension is built from the kernels numba compiles (``python -m mechalab.protocol.compiled``,
    under the warm-up's lock: the suite's warm-up may be building it now); a ``lab sim`` in an
    ``aot`` process gives the JIT's trace to the bit and has imported neither numba nor llvmlite."""
    failed, _ = warm_packages(["robot_agent"])
    assert not failed, failed
    assert extension_path("robot_agent").exists()
    scenario, seconds = str(REPO / "scenarios" / "formation_4_obstacle.yaml"), "3.0"
    out = {}
    for mode in ("jit", "aot"):
        env = {**os.environ, "LAB_KERNELS": mode}
        res = subprocess.run([sys.executable, "-c", _RUN, scenario, seconds, str(tmp_path / f"{mode}.npz")],
                             cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr[-2000:]
        assert "no ahead-of-time extension" not in res.stderr and "not in the ahead-of-time" not in res.stderr
        out[mode] = json.loads(res.stdout.strip().splitlines()[-1])
    assert out == {"jit": {"numba": True, "llvmlite": True}, "aot": {"numba": False, "llvmlite": False}}
    jit, aot = np.load(tmp_path / "jit.npz"), np.load(tmp_path / "aot.npz")
    assert sorted(jit.files) == sorted(aot.files) and len(jit.files) > 10
    assert [k for k in jit.files if not np.array_equal(jit[k], aot[k], equal_nan=True)] == []


def test_a_kernel_is_exported_with_one_signature_read_only_views_merged_helpers_left_out() -> None:
    from numba.core import types
    from numba.core.typing import signature

    rw, ro = types.Array(types.float64, 1, "C"), types.Array(types.float64, 1, "C", readonly=True)
    both = _one_signature("k", [signature(types.boolean, rw, rw), signature(types.boolean, ro, rw)])
    assert both.args == (ro, rw) and both.return_type == types.boolean
    with pytest.raises(RuntimeError, match="2 signatures"):
        _one_signature("k", [signature(types.boolean, rw), signature(types.boolean, types.Array(types.int64, 1, "C"))])
    with pytest.raises(RuntimeError, match="2 signatures"):
        _one_signature("k", [signature(types.boolean, rw), signature(types.float64, rw)])
    # what a kernel typed a helper with (a literal flag, an omitted default) is no entry point:
    # a fresh clone's cold compile left matvec3 with two such, and the pkm's build refused it
    flag, omitted = types.literal(True), types.Omitted(False)
    assert _one_signature("k", [signature(types.none, rw, omitted), signature(types.none, rw, flag)]) is None
    assert _one_signature("k", [signature(types.none, rw, flag), signature(types.none, rw, types.boolean)]).args == (
        rw, types.boolean)


def test_a_kernel_the_extension_lacks_warns_once_and_runs_as_python(caplog: pytest.LogCaptureFixture) -> None:
    def twice(x: float) -> float:
        return 2.0 * x

    twice.__module__ = "mechalab.services.robot_agent.example"
    assert export_name(twice) == "example__twice"
    wrapped = _not_built(twice)
    with caplog.at_level(logging.WARNING, logger="mechalab.protocol.compiled"):
        assert [wrapped(1.5), wrapped(2.0)] == [3.0, 4.0]
    assert [r.getMessage() for r in caplog.records].count(
        "kernel mechalab.services.robot_agent.example.twice is not in the ahead-of-time extension (its warm-up "
        "never called it): running it as Python") == 1


def test_the_kernels_mode_is_jit_or_aot() -> None:
    assert kernels_mode({}) == "jit" and kernels_mode({"LAB_KERNELS": " AOT "}) == "aot"
    with pytest.raises(ConfigError, match="LAB_KERNELS='numba'"):
        kernels_mode({"LAB_KERNELS": "numba"})
