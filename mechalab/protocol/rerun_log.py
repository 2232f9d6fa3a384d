"""The shape of a mechalab Rerun recording: entity paths, the blueprint, small ``log_*`` helpers.

Every service logs into the same recording id (``mechalab.protocol.recording``), each into its own subtree:

    world/arena, world/obstacles                   static scene (metres, lab frame)
    world/robots/<id>/truth                        true pose (plant; evaluation only)
    world/robots/<id>/estimate                     what the robot believes (camera + odometry)
    world/robots/<id>/reference                    its reference point
    world/detections                               poses broadcast by the localizer
    camera/image, camera/detections                the overhead camera frame (downsampled)
    plots/position_error/<id>, plots/heading_error/<id>, plots/v/<id>, plots/omega/<id>
    heli/..., pkm/...                              the rigs

Timelines: ``lab_time`` (seconds of lab time) everywhere; ``frame`` for camera frames.
``rerun`` is imported lazily: only services that record pay for it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from mechalab.protocol.recording import archetypes

if TYPE_CHECKING:
    import rerun as rr

__all__ = ["BLUEPRINTS", "TIMELINE", "blueprint", "heli_blueprint", "log_fleet_frame", "log_scene", "pkm_blueprint",
           "send_fleet_trace"]

TIMELINE = "lab_time"
ROBOT_RADIUS = 0.085  # [m]


def _palette(ids: list[int] | np.ndarray) -> np.ndarray:
    """A stable colour per robot id."""
    hues = (np.asarray(ids, float) * 0.618033988749895) % 1.0
    import colorsys

    return np.array([[int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.75, 0.95)] for h in hues], dtype=np.uint8)


def blueprint(camera: bool = True, rigs: bool = False) -> Any:
    """World view, camera view and error plots (and the rigs' panels when they run)."""
    import rerun.blueprint as rrb

    side = [rrb.TimeSeriesView(origin="plots/position_error", name="position error [m]"),
            rrb.TimeSeriesView(origin="plots/heading_error", name="heading error [rad]"),
            rrb.TimeSeriesView(origin="plots/v", name="v [m/s]")]
    if camera:
        side.insert(0, rrb.Spatial2DView(origin="camera", name="overhead camera"))
    main = [rrb.Spatial2DView(origin="world", name="world (lab frame, m)"), rrb.Vertical(*side)]
    if rigs:
        main.append(rrb.Vertical(rrb.TimeSeriesView(origin="heli", name="helicopter"),
                                 rrb.TimeSeriesView(origin="pkm", name="parallel robot")))
    return rrb.Blueprint(rrb.Horizontal(*main), collapse_panels=True)


def heli_blueprint() -> Any:
    """The helicopter rig's recording: angles against the model, errors, voltages, estimates."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Vertical(
        rrb.TimeSeriesView(origin="/heli/angles", name="angles vs model"),
        rrb.TimeSeriesView(origin="/heli/error", name="errors e1, e2"),
        rrb.TimeSeriesView(origin="/heli/voltage", name="motor voltages"),
        rrb.TimeSeriesView(origin="/heli/params", name="parameter estimates"),
    ))


def pkm_blueprint() -> Any:
    """The parallel robot's recording: the 3-D scene, the eye-in-hand camera, its error plots."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/pkm/world", name="robot, ball, table (base frame, m)"),
        rrb.Vertical(
            rrb.Spatial2DView(origin="/pkm/camera", name="eye-in-hand camera"),
            rrb.TimeSeriesView(origin="/pkm/error", name="visual error e = p* − p_cb [mm]"),
            rrb.TimeSeriesView(origin="/pkm/speed", name="end-effector speed [m/s]"),
            rrb.TimeSeriesView(origin="/pkm/condition", name="condition index"),
        ),
    ), collapse_panels=True)


BLUEPRINTS: dict[str, Callable[[], Any]] = {"fleet": blueprint, "heli": heli_blueprint, "pkm": pkm_blueprint}
"""A live service's recording names its blueprint (the Rerun writer makes it: no rerun in the service)."""


def log_scene(rec: rr.RecordingStream, arena: list[float] | tuple[float, ...], obstacles: np.ndarray,
              ids: list[int]) -> None:
    """Static: the arena outline, the obstacles, the series styling of every robot."""
    rr = archetypes(rec)

    xmin, ymin, xmax, ymax = arena
    rec.log("world/arena", rr.LineStrips2D([[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
                                           colors=[[120, 120, 120]]), static=True)
    if len(obstacles):
        obs = np.asarray(obstacles, float)
        rec.log("world/obstacles", rr.Points2D(obs[:, :2], radii=obs[:, 2], colors=[[200, 60, 60]],
                                               labels=[f"obstacle {k}" for k in range(len(obs))]), static=True)
    colors = _palette(ids)
    for rid, c in zip(ids, colors, strict=True):
        for plot in ("position_error", "heading_error", "v", "omega"):
            rec.log(f"plots/{plot}/{rid}", rr.SeriesLines(colors=[c], names=[f"robot {rid}"]), static=True)


_STYLED: dict[int, set[tuple[str, tuple[int, ...]]]] = {}  # per recording: entities whose style is logged


def log_fleet_frame(rec: rr.RecordingStream, t: float, ids: list[int], truth: np.ndarray | None = None,
                    estimate: np.ndarray | None = None, reference: np.ndarray | None = None) -> None:
    """One instant of the fleet in the world view (live services call this at their own rate).
    Radii, colours and labels go once per entity and robot set; later instants send positions
    only (Rerun's partial updates: the viewer joins the latest style) — 40 % of the bytes."""
    rr = archetypes(rec)

    rec.set_time(TIMELINE, duration=t)
    styled = _STYLED.setdefault(id(rec), set())
    key_ids = tuple(ids)
    colors = _palette(ids)
    labels = [str(i) for i in ids]

    def first(entity: str) -> bool:
        if (entity, key_ids) in styled:
            return False
        styled.add((entity, key_ids))
        return True

    for name, poses in (("truth", truth), ("estimate", estimate)):
        if poses is None:
            continue
        p = np.asarray(poses, float)
        heading = 0.12 * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])
        entity = f"world/robots/{name}"
        if first(entity):
            rec.log(entity, rr.Points2D(p[:, :2], radii=ROBOT_RADIUS, colors=colors, labels=labels))
            rec.log(f"{entity}/heading", rr.Arrows2D(origins=p[:, :2], vectors=heading, colors=colors))
        else:
            rec.log(entity, rr.Points2D.from_fields(positions=p[:, :2]))
            rec.log(f"{entity}/heading", rr.Arrows2D.from_fields(origins=p[:, :2], vectors=heading))
    if reference is not None:
        ref = np.asarray(reference, float)
        entity = "world/robots/reference"
        if first(entity):
            rec.log(entity, rr.Points2D(ref[:, :2], radii=0.02, colors=colors))
        else:
            rec.log(entity, rr.Points2D.from_fields(positions=ref[:, :2]))


def send_fleet_trace(rec: rr.RecordingStream, ids: list[int], t: np.ndarray, truth: np.ndarray, ref: np.ndarray,
                     vel: np.ndarray, estimate: np.ndarray | None = None) -> None:
    """A whole run at once (``lab sim``, ``lab replay``): paths and time series with ``send_columns``.

    ``truth``, ``ref``, ``estimate`` (T, N, 3); ``vel`` (T, N, 2).
    """
    import rerun as rr

    times = rr.TimeColumn(TIMELINE, duration=t)
    e_pos = np.linalg.norm(truth[:, :, :2] - ref[:, :, :2], axis=2)
    e_head = np.angle(np.exp(1j * (ref[:, :, 2] - truth[:, :, 2])))
    for k, rid in enumerate(ids):
        rec.send_columns(f"plots/position_error/{rid}", indexes=[times],
                         columns=rr.Scalars.columns(scalars=e_pos[:, k]))
        ok = np.isfinite(e_head[:, k])
        if ok.any():
            rec.send_columns(f"plots/heading_error/{rid}", indexes=[rr.TimeColumn(TIMELINE, duration=t[ok])],
                             columns=rr.Scalars.columns(scalars=e_head[ok, k]))
        rec.send_columns(f"plots/v/{rid}", indexes=[times], columns=rr.Scalars.columns(scalars=vel[:, k, 0]))
        rec.send_columns(f"plots/omega/{rid}", indexes=[times], columns=rr.Scalars.columns(scalars=vel[:, k, 1]))
    colors = _palette(ids)
    paths = [truth[:, k, :2] for k in range(len(ids))]
    rec.log("world/paths/truth", rr.LineStrips2D(paths, colors=colors, radii=0.004), static=True)
    refs = [ref[:, k, :2][np.isfinite(ref[:, k, 0])] for k in range(len(ids))]
    rec.log("world/paths/reference", rr.LineStrips2D(refs, colors=colors // 2 + 60, radii=0.002), static=True)
    step = max(1, len(t) // 500)  # the moving robots, at up to ~500 instants
    for j in range(0, len(t), step):
        log_fleet_frame(rec, float(t[j]), ids, truth[j], None if estimate is None else estimate[j], ref[j])
