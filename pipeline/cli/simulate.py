"""``ppc simulate SCENE.json``: run a scene and report (JSON summary, figure, Rerun recording).

Exit codes: 0 the target was reached without penetration, 1 the run ended otherwise (the summary
says why), 2 the scene (or an option, or an output path) was refused before any motion.
"""

from __future__ import annotations

import argparse
import json

from pipeline.cli.options import add_rerun_argument

HELP = "run a scene file (point mass or robot) with a motion method and summarise it"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene file (JSON, see README: Scene files)")
    parser.add_argument(
        "--method", default="ppc",
        help="motion method: ppc, mds, hqp, or a variant as in `ppc compare --methods` such as "
        "ppc-noescape (ppc without the local-minimum escape) (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    parser.add_argument(
        "--plot", metavar="PATH.png",
        help="write a figure: 3-D view, top view coloured by clearance, clearance over time with events",
    )  # fmt: skip
    add_rerun_argument(parser)
    parser.add_argument("--no-escape", action="store_true", help="disable local-minimum escape")
    parser.add_argument(
        "--deactivation", choices=("rule", "fade", "off"), default="rule",
        help="obstacles left behind: the paper's rule, faded, or never deactivated (default: %(default)s)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from motion.generator import GeneratorOptions
    from motion.scenes.scene import load_scene
    from motion.scenes.simulate import simulate
    from pipeline.errors import EvaluationError
    from pipeline.evaluation.compare import VARIANTS, check_methods
    from pipeline.outputs import writable_file
    from pipeline.recording import check_spec

    check_methods([args.method], "--method")
    if args.plot:
        writable_file(args.plot, "--plot", EvaluationError)
    check_spec(args.rerun)
    scene = load_scene(args.scene)
    method, overrides = VARIANTS.get(args.method, (args.method, {}))
    options = GeneratorOptions(
        reach_tolerance=scene.tolerance,
        escape=not args.no_escape and overrides.get("escape", True),
        deactivation=args.deactivation,
    )
    try:
        result = simulate(scene, method=method, options=options)
    except ValueError as exc:  # a baseline refusing the scene (e.g. an unsupported space)
        raise EvaluationError(f"{args.scene}: --method {args.method}: {exc}") from None
    summary = result.summary
    summary["method"] = args.method
    if args.rerun != "off":
        summary["recording"] = write_recording(args.rerun, scene, result)
    if args.plot:
        summary["plot"] = str(args.plot)
    # results first: a figure that fails to draw must not lose them
    print(json.dumps(summary) if args.json else format_summary(summary, scene.space), flush=True)
    if args.plot:
        write_plot(args.plot, scene, result, args.method)
    return 0 if summary["reached"] and not summary["penetrated"] else 1


def format_summary(s: dict, space: str = "task") -> str:
    """The summary a person reads: metres in task space, radians in joint space."""
    ttr = "never" if s["time_to_reach"] is None else f"{s['time_to_reach']:.2f} s"
    levels = ", ".join("-" if v is None else f"{v:.3f}" for v in s["min_level"])
    if space == "joint":
        dist, length = f"{s['final_distance']:.4f} rad", f"{s['path_length']:.3f} rad"
    else:
        dist, length = f"{s['final_distance'] * 1000:.2f} mm", f"{s['path_length']:.3f} m"
    lines = [
        f"scene {s['scene']} ({s['method']}): {'reached' if s['reached'] else 'NOT reached'}, time to reach {ttr}",
        f"  final distance {dist}, path length {length}, steps {s['steps']}",
        f"  penetrated: {s['penetrated']}, min level per obstacle (1 = surface): [{levels}]",
        f"  escapes: {s['escapes']}, median step {s['step_us_median']} us",
    ]
    if s.get("min_link_clearance") is not None:
        lines.append(f"  min link clearance {s['min_link_clearance']:.4f} m")
    for key, label in (("error", "refused"), ("reason", "reason")):
        if s.get(key):
            lines.append(f"  {label}: {s[key]}")
    return "\n".join(lines)


def scene_events(scene, result) -> list:
    """Obstacles appearing or vanishing, target changes and escapes, as figure events."""
    from pipeline.evaluation.plots import PathEvent

    events = [
        PathEvent(so.appear_at, "appear", f"{so.obstacle.id} appears")
        for so in scene.obstacles
        if so.appear_at > 0
    ]
    events += [
        PathEvent(so.vanish_at, "vanish", f"{so.obstacle.id} vanishes")
        for so in scene.obstacles
        if so.vanish_at is not None
    ]
    events += [PathEvent(at, "target", "target changes") for at, _ in scene.target_changes]
    events += [
        PathEvent(e["t"], "escape", f"escape: {e.get('strategy', '')}")
        for e in result.events
        if e["event"] == "escape"
    ]
    if result.summary.get("error"):
        events.append(PathEvent(float(result.times[-1]) if len(result.times) else 0.0, "status", "refused"))
    return sorted(events, key=lambda e: e.t)


def write_plot(path: str, scene, result, method: str):
    """3-D view, top view coloured by clearance and clearance over time (task space), or the arm
    and its C-space path (joint space)."""
    import numpy as np

    title = f"{scene.name}: {method}, {'reached' if result.summary['reached'] else 'not reached'}"
    if result.summary.get("time_to_reach") is not None:
        title += f" in {result.summary['time_to_reach']:.1f} s"
    if scene.space == "joint" and scene.robot is not None:
        from motion.robot.cspace import load_task_obstacles, sidecar_path
        from motion.robot.model import load_robot
        from pipeline.evaluation.cspace_figure import plot_cspace_run

        side = sidecar_path(scene.path) if scene.path else None
        task = [o.shape for o in load_task_obstacles(side).obstacles] if side and side.is_file() else []
        cspace = [so.obstacle.shape for so in scene.obstacles]
        return plot_cspace_run(
            path, load_robot(scene.robot.model), result.joints, cspace, task, scene.final_target, title=title
        )
    from pipeline.evaluation.plots import FigureObstacle, save_run_figure_of

    obstacles = [
        FigureObstacle(so.obstacle.id, so.obstacle.shape, so.appear_at, so.vanish_at)
        for so in scene.obstacles
    ]
    times = np.concatenate([[0.0], result.times])
    paths = {method: (times, np.vstack([scene.start, result.positions]))}
    desired = getattr(result, "desired_positions", None)
    if desired is not None:  # on the arm: the generated path is what the barrier keeps out
        paths = {f"{method} (generated)": (times, np.vstack([scene.start, desired])),
                 f"{method} (arm)": paths[method]}  # fmt: skip
    targets = [(0.0, np.asarray(scene.target))] + [(at, np.asarray(t)) for at, t in scene.target_changes]
    highlight = f"{method} (arm)" if desired is not None else None
    return save_run_figure_of(
        path, title, obstacles, paths, scene.start, targets, scene_events(scene, result), highlight=highlight
    )


def write_recording(spec: str, scene, result, every: float = 0.02) -> str | None:
    """Obstacles (with their presence windows), path, start, targets, speed and the minimum
    clearance, and the arm, on the ``time`` timeline sampled every ``every`` seconds (as columns)."""
    import numpy as np

    import pipeline.recording as rec_mod
    from pipeline.evaluation.plots import FigureObstacle, clearance

    task = scene.dim == 3
    corners = (
        np.vstack(
            [scene.start, scene.target] + [so.obstacle.shape.surface_mesh(6)[0] for so in scene.obstacles]
        )
        if task
        else None
    )
    focus = (corners.min(0), corners.max(0)) if corners is not None else None
    rec = rec_mod.open_recording(spec, app_id="ppc-simulate", focus=focus)
    stride = max(1, int(round(every / scene.dt)))
    idx = np.arange(0, len(result.times), stride)
    times, positions = result.times[idx], result.positions[idx]
    if task:
        _log_scene(rec, scene)
        rec.log_point(rec_mod.START, scene.start, color=[30, 160, 60], radius=0.012, static=True)
        rec.log_point_series(rec_mod.EE, times, positions)
        windows = [
            FigureObstacle(so.obstacle.id, so.obstacle.shape, so.appear_at, so.vanish_at)
            for so in scene.obstacles
        ]
        low = clearance(windows, times, positions)
        rec.name_series(rec_mod.CLEARANCE_MIN, "tool: min over obstacles of level - 1", [200, 40, 40])
        rec.log_scalar_series(rec_mod.CLEARANCE_MIN, times[np.isfinite(low)], low[np.isfinite(low)])
        for k in range(0, len(idx), 25):  # the growing path, twice a second
            rec.set_time(float(times[k]))
            rec.log_path(rec_mod.EE_PATH, positions[: k + 1], color=[230, 40, 40])
        rec.set_time(float(times[-1]))
        rec.log_path(rec_mod.EE_PATH, positions, color=[230, 40, 40])
    rec.log_scalar_series(rec_mod.SPEED, times, np.linalg.norm(result.velocities[idx], axis=1))
    joints = getattr(result, "joints", None)
    if joints is not None and scene.robot is not None:
        from motion.robot.model import robot_path

        rec.log_robot_model(robot_path(scene.robot.model))
        rec.log_robot_series(times, joints[idx])
    rec.set_time(float(times[-1]) if len(times) else 0.0)
    rec.log_status("reached" if result.summary["reached"] else "stopped", result.summary.get("error"))
    rec.log_summary(result.summary)
    path = rec.path
    rec.close()
    return None if path is None else str(path)


def _log_scene(rec, scene) -> None:
    """The obstacle set present in each window between events, and the target from each change on."""
    import pipeline.recording as rec_mod

    changes = sorted(
        {0.0} | {t for so in scene.obstacles for t in (so.appear_at, so.vanish_at) if t is not None}
    )
    for t in changes:
        rec.set_time(t)
        present = [so.obstacle for so in scene.obstacles if so.present(t)]
        rec.log_superellipsoids(rec_mod.OBSTACLES, [o.shape for o in present], labels=[o.id for o in present])
    for at, target in [(0.0, scene.target), *scene.target_changes]:
        rec.set_time(at)
        rec.log_point(rec_mod.TARGET, target, color=[40, 90, 255], radius=0.012)
