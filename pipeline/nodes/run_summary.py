"""The summary of a ``ppc run``: assembled from the two nodes' own summaries and how the watching
ended, its exit code, and the text a person reads (units on every figure)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import LaunchError


@dataclass
class Outcome:
    """How the watching ended: exit codes of the nodes, why the parent ended it, a refusal."""

    codes: dict[str, int]
    ended: str = ""  # the parent's reason for ending the run early, if it did
    refused: str = ""  # a node's or the target's refusal: the run's error message
    resolved_target: list[float] | None = None
    target_object: str | None = None
    messages: dict[str, list[str]] = field(default_factory=dict)  # each node's own messages


def summarize_run(opts: Any, plan: Any, out: Outcome, elapsed: float) -> dict[str, Any]:
    """The run summary (keys as ``ppc run --json``) from the nodes' own summaries."""
    motion_s = _read_json(plan.work / "motion.json")
    perception_s = _read_json(plan.work / "perception.json")
    if out.refused and (motion_s is None or perception_s is None):
        raise LaunchError(out.refused)
    if motion_s is None:
        raise LaunchError(
            f"the motion node left no summary (exit {out.codes.get('motion')}):\n{_tail(plan.work / 'motion.log')}"
        )
    failure = None
    if perception_s is None:  # it crashed: the motion's side of the run is still worth reporting
        failure = f"the perception node crashed (exit {out.codes.get('perception')}, log {plan.work / 'perception.log'})"
        perception_s = {
            "frames": None,
            "obstacles_per_frame": [],
            "published": None,
            "perceive_ms_median": None,
        }
    min_level = motion_s.get("min_level", {})
    detail = out.refused or failure or motion_s["detail"] or out.ended
    return {
        "dataset": opts.dataset,
        "frames": perception_s["frames"],
        "obstacles_per_frame": perception_s["obstacles_per_frame"],
        "obstacle_sets_published": perception_s["published"],
        "obstacle_sets_applied": motion_s["obstacle_sets_applied"],
        "reached": motion_s["reached"],
        "status": motion_s["status"],
        "detail": detail,
        "ended": out.ended or None,
        "error": out.refused or None,
        "failure": failure,
        "final_distance": motion_s["final_distance"],
        "final_ee": motion_s["final_ee"],
        "target": out.resolved_target or list(opts.target),
        "target_object": out.target_object,
        "penetrated": motion_s["penetrated"],
        "min_level": min_level,
        "min_clearance_level": min(min_level.values()) if min_level else None,
        "latency_ms_median": motion_s["latency_ms_median"],
        "latency_ms_p99": motion_s["latency_ms_p99"],
        "rejected_messages": motion_s["rejected_messages"],
        "missed_deadlines": motion_s["missed_deadlines"],
        "cycles": motion_s["cycles"],
        "holds": motion_s["holds"],
        "stops": motion_s["stops"],
        "perceive_ms_median": perception_s["perceive_ms_median"],
        "duration": round(elapsed, 3),
        "exit_codes": out.codes,
        "recording": None,
        "plot": opts.plot,
    }


def exit_code(summary: dict[str, Any]) -> int:
    """0 reached without penetration; 2 a node or the target refused the input; 1 otherwise."""
    if summary.get("error") or 2 in summary["exit_codes"].values():
        return 2
    ok = summary["reached"] and not summary["penetrated"] and not summary.get("failure")
    return 0 if ok else 1


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _tail(path: Path, n: int = 20) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


def format_run_summary(s: dict[str, Any]) -> str:
    """The summary a person reads (units on every figure)."""
    lat = s["latency_ms_median"]
    target = ", ".join(f"{x:.3f}" for x in s["target"])
    lines = [
        f"frames: {s['frames']}  obstacles per frame: {s['obstacles_per_frame']}",
        f"target: [{target}] m" + (f" (above {s['target_object']})" if s.get("target_object") else ""),
        f"reached: {'yes' if s['reached'] else 'no'} ({s['status']}{': ' + s['detail'] if s['detail'] else ''}), "
        + ("" if s["final_distance"] is None else f"final distance {s['final_distance']:.4f} m"),
        f"penetrated: {'YES' if s['penetrated'] else 'no'}, minimum clearance level: "
        + ("-" if s["min_clearance_level"] is None else f"{s['min_clearance_level']:.3f} (1 = surface)"),
        "latency perception -> motion: "
        + ("-" if lat is None else f"median {lat:.2f} ms, p99 {s['latency_ms_p99']:.2f} ms"),
        f"rejected messages: {s['rejected_messages']}, missed 1 kHz deadlines: {s['missed_deadlines']}/{s['cycles']}",
        f"recording: {s['recording'] or '-'}" + (f"  plot: {s['plot']}" if s.get("plot") else ""),
        f"duration: {s['duration']:.1f} s",
    ]
    return "\n".join(lines)


__all__ = ["Outcome", "exit_code", "format_run_summary", "summarize_run"]
