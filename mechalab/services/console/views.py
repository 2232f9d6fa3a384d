"""Rich tables of the console: services, robots, acks, the demo's live view and its summary, the
parameters, `lab sim`'s and `lab compare`'s results.  The CLI's commands print them; none computes."""

from __future__ import annotations

import math
from typing import Any

from rich.console import Console, Group, RenderableType
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from mechalab.services.console.commands import SendResult
from mechalab.services.console.status import FleetStatus, ServiceRow

__all__ = [
    "ack_table",
    "compare_table",
    "fit",
    "params_tables",
    "robots_table",
    "services_table",
    "show",
    "sim_tables",
    "split_columns",
    "status_view",
    "summary_tables",
    "swarm_table",
]
WRAP = 30  # [columns] a text column wider than this (and its longest word) wraps rather than splits the table

_STATE_STYLE = {"RUN": "green", "IDLE": "cyan", "ESTOP": "bold red", "WATCHDOG": "red", "STALE": "yellow",
                "PROXIMITY": "magenta"}


def services_table(rows: list[ServiceRow]) -> Table:
    """One row per service instance; the robot agents (one per robot, shown in the robots table)
    are folded into one row per hosting process."""
    table = Table(title="services", title_justify="left")
    for col in ("service", "instance", "pid", "RSS MB", "CPU %", "up s"):
        table.add_column(escape(col), justify="left" if col in ("service", "instance") else "right")
    table.add_column("loops: achieved/nominal Hz (missed, worst lag ms)")
    agents = [r for r in rows if r.service == "robot_agent"]
    hosted = {r.instance for r in agents}
    for r in rows:
        if r.service == "robot_agent":
            continue
        s = r.stats
        if s is None:
            table.add_row(r.service, r.instance, "-", "-", "-", "-", "[yellow]no heartbeat[/]")
            continue
        loops = ", ".join(f"{lp.name} {lp.achieved_hz:.1f}/{lp.nominal_hz:.0f} ({lp.missed}, {lp.late_max_ms:.0f})"
                          for lp in s.loops)
        name = r.service if r.service != "robots" else f"robots ({len(hosted)} agents live)"
        table.add_row(name, r.instance, str(s.pid), f"{s.rss_mb:.0f}", f"{s.cpu_percent:.0f}",
                      f"{s.uptime_s:.0f}", loops or "-")
    if agents and not any(r.service == "robots" for r in rows):
        table.add_row(f"robot_agent ×{len(agents)}", ",".join(sorted(hosted, key=int)), "-", "-", "-", "-", "-")
    return table


def robots_table(st: FleetStatus) -> Table:
    """One row per robot: what it is doing, how well, and how its link is."""
    table = Table(title="robots", title_justify="left")
    cols = ("id", "state", "mode / ctl", "x, y [m], θ [°]", "e_pos [mm]", "e_θ [°]", "age [ms]", "v, ω", "V",
            "link tx/rx rej crc gap lost")
    for col in cols:
        right = col in ("id", "e_pos [mm]", "e_θ [°]", "age [ms]", "V")
        table.add_column(escape(col), justify="right" if right else "left")
    for rid in sorted(st.robots_live | set(st.robots)):
        t = st.robots.get(rid)
        if t is None:
            table.add_row(str(rid), "[yellow]no telemetry[/]", *["-"] * (len(cols) - 2))
            continue
        live = rid in st.robots_live
        state = t.state if live else f"{t.state} (gone)"
        lk = t.link
        table.add_row(
            str(rid), f"[{_STATE_STYLE.get(t.state, 'white')}]{state}[/]", f"{t.mode} / {t.controller}",
            f"{t.pose[0]:+.3f}, {t.pose[1]:+.3f}, {math.degrees(t.pose[2]):+4.0f}",
            f"{t.error_position * 1e3:.1f}", f"{math.degrees(t.error_heading):+.1f}",
            "-" if t.pose_age < 0 else f"{t.pose_age * 1e3:.0f}", f"{t.u[0]:+.2f}, {t.u[1]:+.2f}",
            f"{t.battery:.1f}",
            f"{lk.kind} {lk.tx_frames}/{lk.rx_frames} {lk.rx_rejected} {lk.crc_errors} {lk.seq_gaps} {lk.lost}")
    return table


def camera_line(st: FleetStatus) -> str:
    if st.frame is None:
        return "camera: no pose frame heard"
    f = st.frame
    rate = "-" if st.pose_rate is None else f"{st.pose_rate:.1f} Hz"
    missing = ", ".join(f"{m.id} ({m.misses})" for m in f.not_found) or "none"
    return (f"camera: frame {f.frame}, {len(f.poses)} robots found, not found: {missing}; rate {rate}, "
            f"processing {f.processing_time * 1e3:.1f} ms, age {(st.frame_age or 0) * 1e3:.0f} ms")


def swarm_line(st: FleetStatus) -> str | None:
    """The manipulator swarm's state as its agents report it (``moving`` or the stall)."""
    states = {r.instance: r.stats.info["swarm"] for r in st.services
              if r.service == "manipulator" and r.stats is not None and "swarm" in r.stats.info}
    if not states:
        return None
    stalled = sorted({v for v in states.values() if v != "moving"})
    if not stalled:
        return f"swarm: moving ({len(states)} members)"
    return f"swarm: [bold yellow]STALLED[/] — {escape(stalled[0])}"


def status_view(st: FleetStatus, title: str = "") -> Group:
    parts: list[Any] = [services_table(st.services)]
    line = swarm_line(st)
    if line is not None:
        parts.append(line)
    if st.robots_live or st.robots:
        parts.append(robots_table(st))
    parts.append(camera_line(st))
    if title:
        parts.insert(0, title)
    return Group(*parts)


def ack_table(res: SendResult, what: str) -> Table:
    table = Table(title=f"{what}: cmd {res.cmd_id & 0xFFFF:04x}, {res.attempts} attempt(s)", title_justify="left")
    for col in ("robot", "ack", "state", "latency [ms]", "reason"):
        table.add_column(escape(col), justify="right" if col in ("robot", "latency [ms]") else "left")
    for rid in sorted(set(res.expected) | set(res.acks)):
        a = res.acks.get(rid)
        if a is None:
            table.add_row(str(rid), "[bold red]none[/]", "-", "-", "no ack after retries")
        else:
            table.add_row(str(rid), "[green]ok[/]" if a.ok else "[red]refused[/]", a.state,
                          f"{res.latency[rid] * 1e3:.1f}", a.reason)
    return table


def summary_tables(summary: dict[str, Any]) -> list[Table]:
    """The demo's closing summary (see ``mechalab.services.console.summary``)."""
    robots = Table(title=f"run {summary['run']}: tracking (ground truth against reference, after "
                         f"{summary['settle_s']:.0f} s)", title_justify="left")
    for col in ("robot", "RMS pos. [mm]", "median pos. [mm]", "max pos. [mm]", "RMS heading [°]", "final pos. [mm]",
                "link", "tx", "rx", "rejected", "crc errors", "seq gaps", "lost", "STALE samples"):
        robots.add_column(escape(col), justify="left" if col == "link" else "right")
    for rid, m in summary["robots"].items():
        robots.add_row(str(rid), _mm(m["rms_position_error_m"]), _mm(m["median_position_error_m"]),
                       _mm(m["max_position_error_m"]),
                       _deg(m["rms_heading_error_rad"]), _mm(m["final_position_error_m"]), m["link"]["kind"],
                       *(str(m["link"][k]) for k in ("tx", "rx", "rejected", "crc_errors", "seq_gaps", "lost")),
                       str(m["stale_samples"]))
    fleet = Table(show_header=False, title="fleet", title_justify="left")
    d, c = summary["min_robot_distance_m"], summary["min_obstacle_clearance_m"]
    fleet.add_row("min distance between robot centres", "-" if d is None else f"{d:.3f} m")
    fleet.add_row("min clearance robot edge to obstacle edge", "-" if c is None else f"{c:.3f} m")
    fleet.add_row("pose frames recorded / published", f"{summary['frames_recorded']} / {summary['frames_published']}"
                  f" (lost {summary['frames_lost']})")
    fleet.add_row("pose rate", f"{summary['pose_rate_hz']:.2f} Hz")
    fleet.add_row("robot-frames with a robot not found", str(summary["not_found"]))
    fleet.add_row("rows recorded", ", ".join(f"{k} {v}" for k, v in summary["rows"].items() if v))
    if summary.get("estop_ms") is not None:
        fleet.add_row("e-stop: all robots stopped (acked) within", f"{summary['estop_ms']:.1f} ms")
    fleet.add_row("converged (every robot's final error < 30 mm) / collision",
                  f"{'yes' if summary.get('converged') else 'no'} / {'YES' if summary.get('collision') else 'no'}")
    stops = ", ".join(f"robot {rid}: " + " ".join(f"{k}×{v}" for k, v in sorted(m.get("entered", {}).items())
                                                   if k in ("STALE", "WATCHDOG", "PROXIMITY", "ESTOP"))
                      for rid, m in summary["robots"].items() if any(
                          k in ("STALE", "WATCHDOG", "PROXIMITY", "ESTOP") for k in m.get("entered", {})))
    fleet.add_row("stops entered (state×times)", stops or "none")
    tables = [robots, fleet]
    counters = {k: v for k, v in summary.get("counters", {}).items() if v and any(
        w in k for w in ("fault.", ".rejected", ".stale", ".duplicate", ".overflow", "crc", "watchdog",
                         "cmd.", "lost", "seq_gaps"))}
    if counters:
        faults = Table(title="faults injected and what caught them (summed over services)", title_justify="left")
        faults.add_column("counter")
        faults.add_column("count", justify="right")
        for k, v in counters.items():
            faults.add_row(k, str(v))
        tables.append(faults)
    return tables


def _mm(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.1f}"


def _deg(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{math.degrees(v):.2f}"


def params_tables() -> list[Table]:
    """``lab params list``: the gains, the limits and each reference's parameters."""
    from mechalab.protocol.gains import GAINS, LIMITS
    from mechalab.protocol.references import REFERENCE_PARAMS

    out = []
    for title, table in (("gains", GAINS), ("limits", LIMITS), *((f"reference {k}", v) for k, v in
                                                                 REFERENCE_PARAMS.items() if v)):
        t = Table(title=title, title_justify="left")
        for col in ("name", "min", "max", "default", "unit", "meaning"):
            t.add_column(escape(col))
        for name, spec in table.items():
            t.add_row(name, f"{spec.lo:g}", f"{spec.hi:g}", f"{spec.default:g}", spec.unit, spec.doc)
        out.append(t)
    return out


def sim_tables(metrics: dict) -> list[Table]:
    ev = metrics.get("evaluation", {}).get("robots", {})
    robots = Table(title=f"scenario {metrics['scenario']} (seed {metrics['seed']}, camera {metrics.get('camera')})")
    for col in ("robot", "RMS pos. error [mm]", "final pos. error [mm]", "final heading error [deg]",
                "converged at [s]", "max error [mm]", "APF [s]", "least dist. [m]", "V_l bound radius [mm]"):
        robots.add_column(escape(col), justify="right")
    for rid, m in metrics["robots"].items():
        head = m["final_heading_error_rad"]
        conv = m["converge_time_s"]
        e = ev.get(rid, {})
        near = e.get("min_robot_distance_m")
        rad = (e.get("lyapunov") or {}).get("ultimate_radius_m")
        robots.add_row(rid, f"{m['rms_position_error_m'] * 1e3:.1f}", f"{m['final_position_error_m'] * 1e3:.1f}",
                       "-" if head is None else f"{head * 57.29578:.2f}", "no" if conv is None else f"{conv:.1f}",
                       f"{m['max_position_error_m'] * 1e3:.0f}", f"{e.get('apf_active_s', 0.0):.1f}",
                       "-" if near is None else f"{near:.3f}", "-" if rad is None else f"{rad * 1e3:.0f}")
    fleet = Table(show_header=False, title="fleet")
    d, c = metrics["min_robot_distance_m"], metrics["min_obstacle_clearance_m"]
    fleet.add_row("min distance between robots (centres)", "-" if d is None else f"{d:.3f} m")
    fleet.add_row("min clearance to obstacles (edges)", "-" if c is None else f"{c:.3f} m")
    fleet.add_row("collisions", str(metrics["collisions"]))
    rtf = metrics["real_time_factor"]
    fleet.add_row("wall time / real-time factor", f"{metrics['wall_time_s']:.2f} s / {rtf:.1f}x")
    return [robots, fleet]


def swarm_table(m: dict[str, Any]) -> list[Table]:
    robots = Table(title=f"manipulator swarm {m['scenario']}: {m['duration_s']:.0f} s simulated, "
                         f"law {m.get('law', 'gradient')}")
    for col in ("robot", "final error [m]", f"inside r = {m['target_radius_m']} m", "orientation errors [rad]"):
        robots.add_column(escape(col), justify="right")
    for i, (e, ok, a) in enumerate(zip(m["final_error_m"], m["inside_target"], m["final_orientation_error_rad"],
                                       strict=True)):
        robots.add_row(f"A{i}", f"{e:.3f}", "yes" if ok else "no", " ".join(f"{x:.3f}" for x in a))
    swarm = Table(show_header=False, title="Lyapunov function and constraints")
    swarm.add_row("L start / end", f"{m['L_start']:.1f} / {m['L_end']:.3f}")
    swarm.add_row("L increases between samples; max L̇", f"{m['L_increases']}; {m['Ldot_max']:.2e}")
    swarm.add_row("smallest avoidance values (all > 0: inside D(L))",
                  " ".join(f"{k} {v:.3f}" for k, v in m["min_margins"].items()))
    swarm.add_row("formation distortion: max / after 10 s median, max / final",
                  f"{m['distortion_max_m']:.2f} / {m['distortion_median_after_transient_m']:.3f}, "
                  f"{m['distortion_max_after_transient_m']:.2f} / {m['distortion_final_m']:.3f} m")
    swarm.add_row("RK4 steps (rejected), smallest step", f"{m['rk4_steps']} ({m['rejected_steps']}), "
                  f"{m['min_step_s']:.1e} s")
    ld = m.get("left_domain")
    if ld is not None:
        swarm.add_row("LEFT D(L)", f"at t = {ld['t_s']:.2f} s: {ld['function']} would reach {ld['value']:.3g} "
                      "(no step keeps every avoidance function positive: the run stops there)")
    st = m.get("stall")
    if st is None:
        swarm.add_row("stall (at rest, L > 0 and flat, a robot outside its target)", "none")
    else:
        who = ", ".join(f"A{i} {e:.2f} m" for i, e in zip(st["outside"], st["errors_m"], strict=True))
        swarm.add_row("STALLED", f"since t = {st['since_s']:.1f} s at L = {st['L']:.4g}; outside: {who}")
        swarm.add_row("  held by (largest terms of L)", ", ".join(f"{k} {v:.3g}" for k, v in st["held_by"]))
    swarm.add_row("wall time", f"{m['wall_s']:.1f} s")
    return [robots, swarm]


def gallery_view(columns: tuple[str, ...], rows: list[list[str]]) -> Table:
    """``lab gallery``'s metrics (``gallery.gallery_rows``), one row per experiment."""
    t = Table(title="seed 000's experiments", title_justify="left")
    for col in columns:
        t.add_column(escape(col), justify="left" if col in ("scenario", "experiment") else "right")
    for row in rows:
        t.add_row(*(escape(c) for c in row))
    return t


def sweep_table(rows: list[dict[str, Any]], axes: list[str]) -> Table:
    """One row per combination of a sweep's grid: runs, converged without collision, failed, and
    the median and worst over the seeds of the final error and the least robot distance."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r["params"].get(a) for a in axes), []).append(r)
    table = Table(title="sweep", title_justify="left")
    for col in (*axes, "runs", "ok", "failed", "final err. median / worst [mm]", "least distance median / worst [m]"):
        table.add_column(escape(col), justify="left" if col in axes else "right")

    def finite(key: str, members: list[dict[str, Any]]) -> list[float]:
        return [float(m[key]) for m in members if m.get(key) is not None and math.isfinite(m[key])]

    for combo, members in groups.items():
        err = finite("final_position_error_m", members)
        dist = finite("min_robot_distance_m", members)
        ok = sum(1 for m in members if m["status"] == "ok" and m.get("ok"))
        failed = sum(1 for m in members if m["status"] != "ok")
        e = f"{1e3 * sorted(err)[len(err) // 2]:.1f} / {1e3 * max(err):.1f}" if err else "-"
        d = f"{sorted(dist)[len(dist) // 2]:.3f} / {min(dist):.3f}" if dist else "-"
        table.add_row(*(f"{v:g}" if isinstance(v, float) else str(v) for v in combo), str(len(members)),
                      f"{ok}/{len(members)}", str(failed), e, d)
    return table


def compare_table(summary: dict[str, Any]) -> Table:
    t = Table(title=f"{summary['scenario']}: offline vs live, RMS after {summary['settle_s']:.0f} s (run "
                    f"{summary['run']})", title_justify="left")
    for col in ("robot", "offline RMS [mm]", "live RMS [mm]", "live/offline", "offline least dist. [m]",
                "live least dist. [m]"):
        t.add_column(escape(col), justify="right")
    for rid, r in summary["robots"].items():
        def mm(v: float | None) -> str:
            return "-" if v is None else f"{v * 1e3:.2f}"

        def m3(v: float | None) -> str:
            return "-" if v is None else f"{v:.3f}"

        t.add_row(rid, mm(r["offline_rms_m"]), mm(r["live_rms_m"]), "-" if r["ratio"] is None else f"{r['ratio']:.2f}",
                  m3(r["offline_min_distance_m"]), m3(r["live_min_distance_m"]))
    return t


# --- fitting a terminal's width --------------------------------------------------------------------
def _cell_widths(cell: RenderableType) -> tuple[int, int]:
    """(its widest line, its longest word) in terminal cells."""
    text = Text.from_markup(cell) if isinstance(cell, str) else cell if isinstance(cell, Text) else None
    if text is None:
        return 8, 8
    lines = text.plain.splitlines() or [""]
    widest = max(Text(line).cell_len for line in lines)
    word = max((Text(w).cell_len for line in lines for w in line.split()), default=0)
    return widest, word


def _needed(table: Table) -> list[int]:
    """Each column's width with padding and its border: its natural width, but a wide text column
    only as wide as its longest word or WRAP (there it wraps between words, never cut to '…')."""
    out = []
    for col in table.columns:
        cells = [col.header, *col._cells] if table.show_header else list(col._cells)
        widest, word = (max(w) for w in zip(*(_cell_widths(c) for c in cells), strict=True)) if cells else (1, 1)
        out.append(min(widest, max(word, WRAP)) + 2 * table.padding[1] + 1)
    return out


def split_columns(table: Table, width: int, keep: int = 1) -> list[Table]:
    """``table`` as it is if it fits ``width``, else as several tables of its columns, each
    repeating the first ``keep`` (what names the row) and titled "(1/n)", "(2/n)"…, so that at 80
    columns a 14-column table is two or three readable ones instead of 14 columns of '…'."""
    need = _needed(table)
    if 1 + sum(need) <= width or len(table.columns) <= keep + 1:
        return [table]
    head, budget = list(range(keep)), width - 1 - sum(need[:keep])
    parts: list[list[int]] = [[]]
    used = 0
    for i in range(keep, len(table.columns)):
        if parts[-1] and used + need[i] > budget:
            parts.append([])
            used = 0
        parts[-1].append(i)
        used += need[i]
    out = []
    for k, cols in enumerate(parts, 1):
        title = table.title if isinstance(table.title, str) or table.title is None else str(table.title)
        t = Table(title=f"{title} ({k}/{len(parts)})" if title else None, title_justify=table.title_justify,
                  show_header=table.show_header, box=table.box, padding=table.padding)
        for i in head + cols:
            c = table.columns[i]
            t.add_column(c.header, justify=c.justify, style=c.style, no_wrap=c.no_wrap)
        for r in range(table.row_count):
            t.add_row(*(table.columns[i]._cells[r] for i in head + cols))
        out.append(t)
    return out


def fit(renderables: list[RenderableType] | tuple[RenderableType, ...], width: int) -> list[RenderableType]:
    """Every table among ``renderables`` (and inside their groups) split to ``width``."""
    out: list[RenderableType] = []
    for r in renderables:
        if isinstance(r, Table):
            out.extend(split_columns(r, width))
        elif isinstance(r, Group):
            out.append(Group(*fit(list(r.renderables), width)))
        else:
            out.append(r)
    return out


def show(console: Console, *renderables: RenderableType) -> None:
    """Print ``renderables`` fitted to the console's width (``COLUMNS``, the terminal's)."""
    for r in fit(renderables, console.width):
        console.print(r)
