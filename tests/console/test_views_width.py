"""Every table the console prints is readable at 80 columns: rendered on a fixed-width console,
no line is wider than the console and no cell is cut to '…' (a table too wide is split into parts
that repeat the row's name); at 200 columns the same tables print whole."""

from __future__ import annotations

import io
from typing import Any

import pytest
from rich.cells import cell_len
from rich.console import Console, RenderableType

from mechalab.protocol.messages import Ack, LinkStats, LoopStats, ServiceStats, Telemetry
from mechalab.services.console import views
from mechalab.services.console.commands import SendResult
from mechalab.services.console.gallery import GALLERY_COLUMNS
from mechalab.services.console.status import FleetStatus, ServiceRow

IDS = [1, 2, 3, 4]


def _summary() -> dict[str, Any]:
    link = {"kind": "cc2500", "tx": 123456, "rx": 123001, "rejected": 1234, "crc_errors": 456, "seq_gaps": 789,
            "lost": 1011}
    robot = {"rms_position_error_m": 0.01234, "median_position_error_m": 0.0111, "max_position_error_m": 0.2345,
             "rms_heading_error_rad": 0.0432, "final_position_error_m": 0.0056, "link": link, "stale_samples": 12345,
             "entered": {"STALE": 3, "WATCHDOG": 1}}
    return {"run": "20261220-174900-demo", "settle_s": 10.0, "robots": {str(r): robot for r in IDS},
            "min_robot_distance_m": 0.412, "min_obstacle_clearance_m": 0.093, "frames_recorded": 74999,
            "frames_published": 75000, "frames_lost": 1, "pose_rate_hz": 24.99, "not_found": 17,
            "rows": {"pose_frames": 74999, "poses": 299996, "telemetry": 60000, "acks": 12, "commands": 3},
            "estop_ms": 7.3, "converged": True, "collision": False,
            "counters": {"fault.drop.robot_cmd": 1234, "rx.poses.rejected": 12, "link.crc_errors": 456}}


def _sim() -> dict[str, Any]:
    robot = {"rms_position_error_m": 0.0123, "final_position_error_m": 0.0045, "final_heading_error_rad": 0.012,
             "converge_time_s": 23.4, "max_position_error_m": 0.876}
    ev = {"min_robot_distance_m": 0.456, "apf_active_s": 12.3, "lyapunov": {"ultimate_radius_m": 0.0123}}
    return {"scenario": "formation_4_obstacle", "seed": 7, "camera": "rendered",
            "robots": {str(r): robot for r in IDS}, "evaluation": {"robots": {str(r): ev for r in IDS}},
            "min_robot_distance_m": 0.456, "min_obstacle_clearance_m": 0.087, "collisions": 0,
            "real_time_factor": 23.4, "wall_time_s": 5.12}


def _swarm() -> dict[str, Any]:
    n = 5
    return {"scenario": "manip_x_5", "duration_s": 60.0, "law": "gradient", "target_radius_m": 0.05,
            "final_error_m": [0.0123] * n, "inside_target": [True] * n,
            "final_orientation_error_rad": [[0.0012, 0.0034, 0.0056]] * n, "L_start": 1234.5, "L_end": 0.012,
            "L_increases": 0, "Ldot_max": -1.2e-5, "min_margins": {"collision": 0.123, "joint": 0.456, "obstacle": 0.3},
            "distortion_max_m": 0.12, "distortion_median_after_transient_m": 0.004,
            "distortion_max_after_transient_m": 0.03, "distortion_final_m": 0.002, "rk4_steps": 60000,
            "rejected_steps": 12, "min_step_s": 1.2e-4, "stall": None, "wall_s": 3.4}


def _status() -> FleetStatus:
    loops = [LoopStats(name="board", nominal_hz=100.0, achieved_hz=99.9, jitter_ms=0.4, missed=1234,
                       late_max_ms=123.0),
             LoopStats(name="control", nominal_hz=50.0, achieved_hz=49.9, jitter_ms=0.4, missed=12, late_max_ms=45.0)]
    rows = [ServiceRow("localizer", "0", ServiceStats(service="localizer", instance="0", pid=123456, rss_mb=234.0,
                                                      cpu_percent=45.0, uptime_s=1234.0, loops=loops[:1])),
            ServiceRow("robots", "1-4", ServiceStats(service="robots", instance="1-4", pid=123457, rss_mb=274.0,
                                                     cpu_percent=88.0, uptime_s=1234.0, loops=loops)),
            ServiceRow("recorder", "0", None)]
    rows += [ServiceRow("robot_agent", str(r), None) for r in IDS]
    tel = {r: Telemetry(robot=r, state="PROXIMITY", mode="formation", controller="vfo_apf",
                        pose=[-1.234, 1.234, 3.1], pose_age=0.123, reference=[0.0, 0.0, 0.0], error_position=0.1234,
                        error_heading=-0.123, u=[-0.45, 1.23], wheel_speed=[0.0, 0.0], torque=[0.0, 0.0],
                        battery=11.9, ir_min=0.2,
                        link=LinkStats(kind="cc2500", tx_frames=123456, rx_frames=123001, rx_rejected=1234,
                                       crc_errors=456, seq_gaps=789, lost=1011)) for r in IDS}
    return FleetStatus(services=rows, robots=tel, robots_live=set(IDS))


def _acks() -> SendResult:
    res = SendResult(cmd_id=0xBEEF, expected=[*IDS, 77], attempts=3)
    res.acks = {1: Ack(cmd_id=1, robot=1, ok=True, state="RUN"),
                2: Ack(cmd_id=1, robot=2, ok=False, state="IDLE",
                       reason="robot 2 runs no trajectory or formation task (mode idle): send a task instead")}
    res.latency = {1: 0.0123, 2: 0.0045}
    return res


def _compare() -> dict[str, Any]:
    r = {"offline_rms_m": 0.0123, "live_rms_m": 0.0145, "ratio": 1.18, "offline_min_distance_m": 0.456,
         "live_min_distance_m": 0.443}
    return {"scenario": "formation_4_obstacle", "settle_s": 10.0, "run": "20261220-174900-demo",
            "robots": {str(i): r for i in IDS}}


TABLES: dict[str, Any] = {
    "status": lambda: [views.status_view(_status())],
    "acks": lambda: [views.ack_table(_acks(), "reference (circle)")],
    "demo summary": lambda: views.summary_tables(_summary()),
    "sim": lambda: views.sim_tables(_sim()),
    "swarm": lambda: views.swarm_table(_swarm()),
    "compare": lambda: [views.compare_table(_compare())],
    "params": views.params_tables,
    "gallery": lambda: [views.gallery_view(GALLERY_COLUMNS, [
        ["formation_4_obstacle", "four robots, a square formation round an obstacle", "4/4 (23.4 s)", "12.3", "4.5",
         "0.0–12.3", "0.456", "0.087", "0", "1234"]] * 3)],
}


def _render(width: int, tables: list[RenderableType]) -> list[str]:
    out = Console(file=io.StringIO(), width=width, force_terminal=False, color_system=None)
    views.show(out, *tables)
    return out.file.getvalue().splitlines()  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", list(TABLES))
def test_every_console_table_is_readable_at_80_columns(name: str) -> None:
    lines = _render(80, TABLES[name]())
    wide = [ln for ln in lines if cell_len(ln) > 80]  # terminal cells (a combining mark takes none)
    cut = [ln for ln in lines if "…" in ln]
    assert not wide and not cut, "\n".join(lines)
    whole = "\n".join(_render(200, TABLES[name]()))
    for token in ("1234", "0.456", "RUN", "vfo_apf", "cc2500", "formation_4_obstacle"):  # nothing lost by splitting
        if token in whole:
            assert token in "\n".join(lines), token


def test_a_wide_table_is_split_into_parts_that_repeat_the_row_name() -> None:
    text = " ".join(" ".join(_render(80, views.summary_tables(_summary()))).split())
    parts = text.count("run 20261220-174900-demo: tracking")
    assert parts >= 2 and f"({parts}/{parts})" in text and f"(1/{parts})" in text, text
    assert text.count("│ robot │") == parts or text.count("┃ robot ┃") == parts, text  # each part names its rows
    wide = " ".join(_render(200, views.summary_tables(_summary())))
    assert wide.count("run 20261220-174900-demo: tracking") == 1 and "(1/" not in wide  # whole where it fits
