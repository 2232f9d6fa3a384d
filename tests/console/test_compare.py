"""``lab compare``: one scenario offline and on the live fleet, measured by the same code."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mechalab.protocol.scenario import load_scenario
from mechalab.services.console.cli import app
from mechalab.services.console.compare import compare
from mechalab.services.console.fleet_figures import FIGURES, write_fleet_figures
from mechalab.services.console.views import compare_table

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.live
@pytest.mark.timeout(240)
def test_offline_and_live_runs_of_a_circle_agree(tmp_path: Path) -> None:
    """circle_1 for 14 s of its reference (RMS after 7 s), ideal camera, RS232: offline tracks to
    a fraction of a millimetre, live within 5 mm — what one late 20 ms control tick at the circle's
    0.25 m/s costs (measured idle: 0.03-0.2 mm; a loaded machine's late ticks raise it) — and the
    two bodies' paths stay within 1 cm (two ticks) of each other from the settle time on; the live
    record gives the whole figure set (an offline one does in ``test_cli``'s ``lab sim --report``:
    drawn here too it was ~2 s of the live lane's time for nothing new)."""
    cmp = compare(load_scenario(SCENARIOS / "circle_1.yaml"), "ideal", "rs232", 14.0, tmp_path)
    s = cmp.summary()
    r = s["robots"]["1"]
    assert r["offline_rms_m"] < 1e-3 and r["live_rms_m"] < 5e-3, r
    off, live = cmp.records
    assert off.t[0] == pytest.approx(0.0, abs=0.05) and live.t[-1] == pytest.approx(14.0, abs=0.15)
    after = live.t >= cmp.settle
    path_off = np.column_stack([np.interp(live.t[after], off.t, off.truth[:, 0, j]) for j in range(2)])
    assert np.linalg.norm(path_off - live.truth[after, 0, :2], axis=1).max() < 1e-2
    names = {p.name for p in write_fleet_figures(live, tmp_path / "live")}
    assert {f"{n}.png" for n in FIGURES} <= names
    # what lab compare prints: the table and, as its last line, this JSON
    line = json.loads(json.dumps(s))
    assert line["scenario"] == "circle_1" and {"offline_rms_m", "live_rms_m", "ratio"} <= set(line["robots"]["1"])
    assert r["ratio"] == pytest.approx(r["live_rms_m"] / r["offline_rms_m"])
    from rich.console import Console

    out = Console(width=200, record=True)
    out.print(compare_table(s))
    text = out.export_text()  # (export clears the record)
    assert "offline vs live" in text and "live/offline" in text


def test_lab_compare_refuses_what_it_cannot_run(tmp_path: Path) -> None:
    runner = CliRunner(env={"COLUMNS": "200"})
    circle = str(SCENARIOS / "circle_1.yaml")
    for args, needle in ((["compare", str(SCENARIOS / "manip_x_5.yaml")], "lab compare runs fleet scenarios"),
                         (["compare", circle, "--camera", "noisy"], "'noisy' is not one of 'rendered', 'ideal'"),
                         (["compare", circle, "--link", "wifi"], "'wifi' is not one of 'rs232', 'cc2500'"),
                         (["compare", circle, "--for", "1"], "must be in [2, 3600]")):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and needle in " ".join(res.output.split()), (args, res.output)
