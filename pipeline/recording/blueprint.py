"""The viewer layout sent with every recording (a Rerun blueprint), so that a file opens on the run
itself rather than on Rerun's automatic layout (one tile per entity, the 3-D view framed on cloud
points out to 9 m, depth drawn over colour).

Three layouts, one per kind of recording, built from the entity paths of :mod:`.paths` only:

- ``run`` (``ppc run``, the nodes): the 3-D workspace (arm, cloud cropped to the workspace,
  translucent obstacles labelled by id, translucent table slab, tool path, start, target, camera
  frustum) beside the colour and the depth image as two separate views, one clearance plot
  (minimum over obstacles of the tool's level - 1, and the links' minimum clearance when logged),
  speed, latency and obstacle count, and the status log;
- ``simulate`` (``ppc simulate``): the 3-D view framed on the scene, clearance and speed, status;
- ``perceive`` (``ppc perceive``): the 3-D view, colour and depth.

The eye of the 3-D view looks at the centre of a box (``focus``: low and high corners, metres,
robot base frame) from a corner above it, far enough to see the whole box.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pipeline.errors import RecordingError
from pipeline.recording.paths import (
    CAMERA_IMAGE,
    CLEARANCE_MIN,
    DEPTH,
    LATENCY,
    LINK_CLEARANCE,
    OBSTACLE_COUNT,
    RGB,
    SPEED,
    STATUS,
    TIME_TIMELINE,
    WORLD,
)

LAYOUTS = ("run", "simulate", "perceive")
# what the 3-D view of a run frames, robot base frame, m: the arm and the table top in front of it
RUN_FOCUS = ((-0.15, -0.55, -0.05), (0.85, 0.45, 0.6))

# the direction the eye looks from (robot base frame): in front of the arm, to its right, above
EYE_DIRECTION = np.array([1.0, -1.1, 0.75])


def eye(focus: tuple[Sequence[float], Sequence[float]]) -> tuple[list[float], list[float]]:
    """(eye position, look target), m: the box ``focus`` seen whole from ``EYE_DIRECTION``."""
    lo, hi = np.asarray(focus[0], dtype=float), np.asarray(focus[1], dtype=float)
    centre = (lo + hi) / 2.0
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 0.2)
    # a 60-degree field of view sees a sphere of this radius from about 1.6 radii away
    position = centre + EYE_DIRECTION / np.linalg.norm(EYE_DIRECTION) * radius * 1.6
    return position.tolist(), centre.tolist()


def _world_view(focus: tuple[Sequence[float], Sequence[float]], name: str) -> Any:
    import rerun.blueprint as rrb

    position, target = eye(focus)
    return rrb.Spatial3DView(
        origin=WORLD,
        name=name,
        # the depth image under the pinhole would be back-projected into a second, uncropped cloud
        contents=[f"{WORLD}/**", f"- {DEPTH}"],
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital, position=position, look_target=target, eye_up=[0.0, 0.0, 1.0]
        ),
        background=[250, 250, 250],
    )


def _camera_views() -> Any:
    import rerun.blueprint as rrb

    return rrb.Horizontal(
        rrb.Spatial2DView(origin=CAMERA_IMAGE, contents=[RGB], name="camera: colour"),
        rrb.Spatial2DView(origin=CAMERA_IMAGE, contents=[DEPTH], name="camera: depth (m)"),
    )


def _plot(name: str, *contents: str) -> Any:
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(
        name=name,
        contents=list(contents),
        plot_legend=rrb.PlotLegend(visible=len(contents) > 1),
        # the x axis spans the whole run, not a window that follows the cursor
        axis_x=rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
            )
        ),
    )


def _clearance_plot() -> Any:
    return _plot(
        "clearance: min over obstacles of level - 1 (tool, 0 = surface); links: m",
        CLEARANCE_MIN,
        LINK_CLEARANCE,
    )


def layout(kind: str, focus: tuple[Sequence[float], Sequence[float]] | None = None) -> Any:
    """The blueprint of one kind of recording (``run``, ``simulate`` or ``perceive``), with the 3-D
    view framed on ``focus`` (default: the arm and the table top in front of it, ``RUN_FOCUS``)."""
    import rerun.blueprint as rrb

    if kind not in LAYOUTS:
        raise RecordingError(f"blueprint {kind!r}: expected one of {', '.join(LAYOUTS)}")
    focus = focus or RUN_FOCUS
    status = rrb.TextLogView(origin=STATUS, name="status")
    if kind == "run":
        side = rrb.Vertical(
            _camera_views(),
            _clearance_plot(),
            _plot("tool speed (m/s)", SPEED),
            _plot("latency perception -> motion (ms)", LATENCY),
            _plot("obstacles applied", OBSTACLE_COUNT),
            status,
            row_shares=[2.2, 1.6, 1.0, 1.0, 1.0, 0.9],
        )
        world = _world_view(focus, "workspace (robot base frame, m)")
    elif kind == "simulate":
        side = rrb.Vertical(_clearance_plot(), _plot("speed (m/s)", SPEED), status, row_shares=[2, 1.4, 1])
        world = _world_view(focus, "scene (m)")
    else:
        side = rrb.Vertical(_camera_views(), status, row_shares=[3, 1])
        world = _world_view(focus, "perceived (robot base frame, m)")
    return rrb.Blueprint(
        rrb.Horizontal(world, side, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # following: the viewer shows the end of the run (the whole path, the final status) at once
        rrb.TimePanel(state="collapsed", timeline=TIME_TIMELINE, play_state="following"),
        auto_views=False,
    )


__all__ = ["LAYOUTS", "eye", "layout"]
