"""The robot's own link under faults: bit errors on RS232 (1e-3 BER, both directions) and 20 % loss
on the cc2500 radio.  Corrupted frames are rejected by CRC and counted; the low-level watchdog
stops a robot whose commands stop (a 1 s cut of one robot's downlink) and it resumes after."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mechalab.services.robot_agent.node import CONTROL_HZ
from tests.faults.harness import IDS, chaos, report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]
PERIOD = 1.0 / CONTROL_HZ  # [s] a command every control tick


def test_rs232_bit_errors_are_rejected_and_the_watchdog_stops_a_robot_without_commands(tmp_path: Path) -> None:
    cut = 14.0  # [s lab]
    # robot 2's downlink is clean for the 0.2 s before the cut, so the last valid command before it
    # is the last one sent — with bit errors there too, a few corrupted frames in a row before the
    # cut made the watchdog trip less than 200 ms after it (measured once: 167 ms)
    faults = {"seed": 3, "rules": [
        *({"key": k, "ber": 1.0e-3} for k in ("lab/*/link/rs232/1/*", "lab/*/link/rs232/3/*", "lab/*/link/rs232/2/up")),
        {"key": "lab/*/link/rs232/2/down", "ber": 1.0e-3, "window_s": [0.0, cut - 0.2]},
        {"key": "lab/*/link/rs232/2/down", "ber": 1.0e-3, "window_s": [cut + 1.0, 1.0e6]},
        {"key": "lab/*/link/rs232/2/down", "loss": "100%", "window_s": [cut, cut + 1.0]},
    ]}
    run = chaos(tmp_path, faults, duration=18.0, link="rs232")
    assert run.result.code == 0, run.output[-3000:]
    s = run.summary
    figures: dict[str, object] = {}
    for r in IDS:
        link = s["robots"][str(r)]["link"]
        c = run.instance_counters("robot_agent", str(r))
        # ~180 bits per frame at 1e-3: ~16 % of frames hit; every one caught (CRC-16, COBS framing)
        assert link["crc_errors"] > 100 and link["rx"] > 1000, link
        if r != 2:  # bit errors alone never starve the watchdog (a corrupted frame is one of 50 per second)
            assert c.get("fw.watchdog_trips", 0) == 0, c
        figures[str(r)] = {"crc_errors_up": link["crc_errors"], "rx": link["rx"], "lost": link["lost"],
                           "fw_watchdog_trips": c.get("fw.watchdog_trips", 0)}
    # the cut robot: its board stops on the watchdog (no valid command for 200 ms) and it resumes
    t_wd = run.entered(2, "WATCHDOG", after=cut - 0.5)
    assert t_wd is not None, run.transitions()
    t_stop = run.stopped_at(2, after=cut)
    t_back = run.entered(2, "RUN", after=t_wd)
    # 200 ms watchdog from the last command, which left up to one 20 ms control period (and a late
    # tick) before the cut; then the report's way up
    assert cut + 0.2 - 2 * PERIOD <= t_wd <= cut + 0.30, t_wd - cut
    assert t_stop is not None and t_stop - cut < 0.35, t_stop
    assert t_back is not None and t_back - (cut + 1.0) < 0.15, t_back
    for r in (1, 3):  # the others never stopped
        assert run.entered(r, "WATCHDOG") is None and run.unexplained_stale(r, after=8.0) == [], run.transitions()
    assert s["converged"] and not s["collision"], s["robots"]
    figures["cut_robot_2"] = {"watchdog_after_ms": (t_wd - cut) * 1e3, "standstill_after_ms": (t_stop - cut) * 1e3,
                              "run_again_after_restore_ms": (t_back - cut - 1.0) * 1e3}
    figures["max_error_mm"] = max(m["max_position_error_m"] for m in s["robots"].values()) * 1e3
    report("rs232_ber_1e-3_and_cut", figures)


RADIO_RUN_S = 14.0  # [s] of formation over the lossy radio


def test_cc2500_loss_is_counted_and_tracking_holds(tmp_path: Path) -> None:
    faults = {"seed": 4, "rules": [{"key": "lab/*/radio/**", "receiver": "robot_agent.*", "loss": "20%"}]}
    run = chaos(tmp_path, faults, duration=RADIO_RUN_S, link="cc2500")
    assert run.result.code == 0, run.output[-3000:]
    s = run.summary
    figures: dict[str, object] = {}
    for r in IDS:
        c = run.instance_counters("robot_agent", str(r))
        dropped = sum(v for k, v in c.items() if k.startswith("rx.radio") and k.endswith("loss.dropped"))
        packets = sum(v for k, v in c.items() if k.startswith("rx.radio") and k.endswith("fault.packets"))
        # the radio carried the run: at least half of it at the control rate (commands alone); a
        # count, not a time bound -- on a loaded machine fewer ticks ran and fewer heartbeats came
        assert packets >= CONTROL_HZ * RADIO_RUN_S / 2, c
        # the drop rate is the rule's, within 4 binomial standard deviations of n packets (a
        # fixed 0.03 was 2.3 sigma at the ~940 packets a loaded run counts)
        assert abs(dropped / packets - 0.2) < 4 * math.sqrt(0.2 * 0.8 / packets), (dropped / packets, c)
        link = s["robots"][str(r)]["link"]
        assert link["kind"] == "cc2500" and link["seq_gaps"] > 0, link  # the lost reports show as gaps
        assert run.entered(r, "WATCHDOG") is None, run.transitions()  # 20 % loss never starves 200 ms
        figures[str(r)] = {"radio_loss": dropped / packets, "seq_gaps": link["seq_gaps"],
                           "fw_watchdog_trips": c.get("fw.watchdog_trips", 0)}
    assert s["converged"] and not s["collision"], s["robots"]
    figures["max_error_mm"] = max(m["max_position_error_m"] for m in s["robots"].values()) * 1e3
    report("cc2500_loss_20", figures)
