"""``ppc simulate SCENE.json``: run a scene and report (JSON summary, figure, Rerun recording).

Exit codes: 0 the target was reached without penetration, 1 the run ended otherwise (the summary
says why), 2 the scene (or an option) was refused before any motion.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "run a scene file (point mass or robot) with a motion method and summarise it"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene file (JSON, see README: Scene files)")
    parser.add_argument("--method", default="ppc", help="ppc (default), mds or hqp")
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    parser.add_argument("--plot", metavar="PATH.png", help="write side and top views of the path")
    parser.add_argument(
        "--rerun", metavar="SPEC", default="off", help="save:PATH.rrd | spawn | connect:URL | off"
    )
    parser.add_argument("--no-escape", action="store_true", help="disable local-minimum escape")
    parser.add_argument(
        "--deactivation", choices=("rule", "fade", "off"), default="rule", help="obstacles left behind"
    )


def run(args: argparse.Namespace) -> int:
    from motion.generator import GeneratorOptions
    from motion.scenes.scene import SceneError, load_scene
    from motion.scenes.simulate import simulate

    try:
        scene = load_scene(args.scene)
        options = GeneratorOptions(
            reach_tolerance=scene.tolerance, escape=not args.no_escape, deactivation=args.deactivation
        )
        result = simulate(scene, method=args.method, options=options)
    except (SceneError, ValueError) as exc:
        print(f"ppc simulate: {exc}", file=sys.stderr)
        return 2
    summary = result.summary
    if args.plot:
        summary["plot"] = str(write_plot(args.plot, scene, result, args.method))
    if args.rerun and args.rerun != "off":
        try:
            summary["recording"] = write_recording(args.rerun, scene, result)
        except ValueError as exc:
            print(f"ppc simulate: {exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
    return 0 if summary["reached"] and not summary["penetrated"] else 1


def format_summary(s: dict) -> str:
    ttr = "never" if s["time_to_reach"] is None else f"{s['time_to_reach']:.2f} s"
    levels = ", ".join("-" if v is None else f"{v:.3f}" for v in s["min_level"])
    lines = [
        f"scene {s['scene']} ({s['method']}): {'reached' if s['reached'] else 'NOT reached'}, time to reach {ttr}",
        f"  final distance {s['final_distance'] * 1000:.2f} mm, path length {s['path_length']:.3f}, steps {s['steps']}",
        f"  penetrated: {s['penetrated']}, min level per obstacle: [{levels}]",
        f"  escapes: {s['escapes']}, median step {s['step_us_median']} us",
    ]
    for key in ("error", "reason"):
        if s.get(key):
            lines.append(f"  {key}: {s[key]}")
    return "\n".join(lines)


def write_plot(path: str, scene, result, method: str):
    """Side and top views of the path (task space), or the arm and its C-space path (joint space)."""
    title = f"{scene.name}: {method}, {'reached' if result.summary['reached'] else 'not reached'}"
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
    from pipeline.evaluation.plots import save_path_figure

    shapes = [(so.obstacle.id, so.obstacle.shape) for so in scene.obstacles]
    paths = {method: result.positions}
    desired = getattr(result, "desired_positions", None)
    if desired is not None:
        paths = {f"{method} (generated)": desired, f"{method} (arm)": result.positions}
    return save_path_figure(
        path, title, shapes, paths, scene.start, scene.target, [t for _, t in scene.target_changes]
    )


def write_recording(spec: str, scene, result, every: float = 0.02) -> str | None:
    """Obstacles (with their presence windows), path, target, speed, clearances and the arm on the
    ``time`` timeline, sampled every ``every`` seconds; series are sent as columns."""
    import numpy as np

    import pipeline.recording as rec_mod

    rec = rec_mod.open_recording(spec, app_id="ppc-simulate")
    stride = max(1, int(round(every / scene.dt)))
    idx = np.arange(0, len(result.times), stride)
    times, positions = result.times[idx], result.positions[idx]
    task = scene.dim == 3
    # obstacles change only at events: log the set present in each window between them
    changes = sorted(
        {0.0} | {t for so in scene.obstacles for t in (so.appear_at, so.vanish_at) if t is not None}
    )
    for t in changes:
        rec.set_time(t)
        present = [so.obstacle for so in scene.obstacles if so.present(t)]
        if task:
            rec.log_superellipsoids(
                rec_mod.OBSTACLES, [o.shape for o in present], labels=[o.id for o in present]
            )
    if task:
        for at, target in [(0.0, scene.target)] + list(scene.target_changes):
            rec.set_time(at)
            rec.log_point(rec_mod.TARGET, target, color=[40, 90, 255], radius=0.012)
        rec.log_point_series(rec_mod.EE, times, positions)
        for so in scene.obstacles:
            window = np.array([so.present(t) for t in times], dtype=bool)
            if window.any():
                rec.log_scalar_series(
                    rec_mod.child(rec_mod.CLEARANCE, so.obstacle.id),
                    times[window],
                    so.obstacle.shape.level(positions[window]) - 1.0,
                )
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
    rec.set_time(float(times[-1]))
    rec.log_status("reached" if result.summary["reached"] else "stopped")
    rec.log_summary(result.summary)
    path = rec.path
    rec.close()
    return None if path is None else str(path)
