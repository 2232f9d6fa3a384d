"""The summary of a recorded run: tracking errors, distances, pose rate, link counters, lost rows.

Everything comes from the database (``analysis.load_run``), so a summary printed by ``lab demo`` and
one computed later from the same database agree.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import Engine, func, select

from mechalab.services.console import db
from mechalab.services.console.analysis import Run

__all__ = ["summarize"]

MOVING = ("trajectory", "formation", "setpoint")
COLLISION = 0.17  # [m] two robot bodies (Ø 170 mm) touch below this centre distance
CONVERGED = 0.03  # [m] a robot has converged if its error at the end of the run is below this


def summarize(engine: Engine, run: Run, settle_s: float = 10.0) -> dict[str, Any]:
    """Figures of ``run``; tracking statistics count from ``settle_s`` after each robot's first task
    began, over the samples where it was running a task (not e-stopped, stale or idle)."""
    robots: dict[str, Any] = {}
    for rid, s in run.robots.items():
        m: dict[str, Any] = {"converged": None, "rms_position_error_m": None, "median_position_error_m": None,
                             "max_position_error_m": None,
                             "rms_heading_error_rad": None, "final_position_error_m": None, "stale_samples": 0,
                             "link": {"kind": "-", "tx": 0, "rx": 0, "rejected": 0, "crc_errors": 0, "seq_gaps": 0,
                                      "lost": 0}}
        if s.t.size:
            moving = np.array([mode in MOVING for mode in s.mode])
            running = moving & np.array([st == "RUN" for st in s.state])
            m["stale_samples"] = int(sum(st == "STALE" for st in s.state))
            last = s.link[-1]
            m["link"] = {"kind": s.link_kind, "tx": int(last[0]), "rx": int(last[1]), "rejected": int(last[2]),
                         "crc_errors": int(last[3]), "seq_gaps": int(last[4]), "lost": int(last[5])}
            if moving.any() and s.truth_t.size:
                t_start = s.t[np.argmax(moving)]
                window = running & (s.t >= t_start + settle_s)
                m["judged_from"] = float(t_start + settle_s)  # [s lab] the errors below are over t >= this
                e_pos, e_head = s.errors()
                if window.any():
                    m["rms_position_error_m"] = float(np.sqrt(np.mean(e_pos[window] ** 2)))
                    m["median_position_error_m"] = float(np.median(e_pos[window]))
                    m["max_position_error_m"] = float(np.max(e_pos[window]))
                    m["rms_heading_error_rad"] = float(np.sqrt(np.mean(e_head[window] ** 2)))
                    m["final_position_error_m"] = float(e_pos[window][-1])
                    m["converged"] = bool(np.median(e_pos[window][-10:]) < CONVERGED)
        robots[str(rid)] = m
    dmin, cmin = run.min_distances()
    conv = [m["converged"] for m in robots.values() if m["converged"] is not None]
    with engine.connect() as conn:
        pf = db.pose_frames
        lo, hi = conn.execute(select(func.min(pf.c.frame), func.max(pf.c.frame)).where(pf.c.run == run.run)).first()
        ev = db.events
        transitions = [(r.fields or {}) for r in conn.execute(
            select(ev.c.fields).where(ev.c.run == run.run, ev.c.text.like("robot %: % -> %")).order_by(ev.c.stamp))]
        st = db.service_stats
        last: dict[tuple[str, str], dict[str, int]] = {}
        loops: dict[str, dict[str, dict[str, float]]] = {}
        for r in conn.execute(select(st.c.service, st.c.instance, st.c.counters, st.c.loops)
                              .where(st.c.run == run.run).order_by(st.c.stamp)):
            last[(r.service, r.instance)] = r.counters or {}
            loops[f"{r.service}/{r.instance}"] = {
                lp["name"]: {k: lp.get(k, 0) for k in ("achieved_hz", "missed", "ticks", "late_max_ms")}
                for lp in r.loops or []}
    entered: dict[str, dict[str, int]] = {}
    for f in transitions:
        rid, new = str(f.get("robot")), str(f.get("new"))
        entered.setdefault(rid, {}).setdefault(new, 0)
        entered[rid][new] += 1
    for rid, m in robots.items():
        m["entered"] = entered.get(rid, {})
    published = 0 if lo is None else int(hi - lo + 1)
    return {
        "run": run.run,
        "settle_s": settle_s,
        "robots": robots,
        "converged": bool(conv) and all(conv),
        "collision": dmin is not None and dmin < COLLISION,
        "min_robot_distance_m": dmin,
        "min_obstacle_clearance_m": cmin,
        "frames_recorded": run.frames,
        "frames_published": published,
        "frames_lost": max(0, published - run.frames),
        "pose_rate_hz": run.pose_rate,
        "not_found": run.counts.get("not_found", 0),
        "rows": {k: v for k, v in run.counts.items()},
        "gaps": run.gaps,
        "counters": aggregate_counters(last),
        "loops": loops,  # per service instance, its last heartbeat's loops: rate, slots missed, worst lag
    }


def aggregate_counters(last: dict[tuple[str, str], dict[str, int]]) -> dict[str, int]:
    """The last heartbeat counters of every service instance, summed over instances by name with
    the ``rx.`` prefix dropped: ``poses.fault.loss.dropped``, ``cmd.stale``, ``fw.watchdog_trips``, …
    (a robots host repeats its agents' counters under its own name; it is left out)."""
    out: dict[str, int] = {}
    for (service, _inst), counters in last.items():
        if service == "robots":
            continue
        for k, v in counters.items():
            name = k.removeprefix("rx.")
            out[name] = out.get(name, 0) + int(v)
    return dict(sorted(out.items()))

