"""Run perception and motion as two OS processes over Zenoh on loopback (``ppc run``).

The parent checks every option first (target, timeouts, output paths, the ``--rerun`` sink), picks
free loopback ports, starts ``ppc perception-node`` and ``ppc motion-node`` with explicit
endpoints, a shared recording id and a shared time origin, watches ``<prefix>/state`` and
``<prefix>/obstacles`` with its own session (:mod:`.watch`), resolves a target taken from the
obstacle set when asked to (:mod:`.targets`) and publishes it on ``<prefix>/target``, stops both
cleanly (SIGINT, then SIGKILL after a grace period), merges their recording parts into one file and
returns one summary.

The run ends when the motion node ends (target reached, or its ``--duration`` passed), when the
perception node ends with an error (its message is repeated on the terminal), when the data ends
without linger, or when the motion stays ``stopped`` for ``STOPPED_GIVE_UP`` s (e.g. a target inside
the table: nothing will change it). :func:`exit_code`: 0 only when the target was reached without
penetration, 2 when a node refused its input, 1 otherwise.
"""

from __future__ import annotations

import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motion.validation import number, vector
from pipeline.bus import Bus, zenoh_config
from pipeline.errors import LaunchError
from pipeline.evaluation.plots import save_run_figure_of
from pipeline.nodes import targets
from pipeline.nodes.children import NodeProcess, free_ports, ppc_command
from pipeline.nodes.run_summary import Outcome, exit_code, format_run_summary, summarize_run
from pipeline.nodes.watch import ProgressLine, TargetSender, Watcher
from pipeline.outputs import writable_dir, writable_file
from pipeline.protocol import Keys
from pipeline.recording import check_spec, merge_recordings, open_recording

# base frame, metres: across the table in front of the arm, beside the objects, 20 cm above the table
DEFAULT_TARGET = (0.45, -0.35, 0.25)  # above the bundled frame's objects, in reach with every link clear
FIRST_STATE_WAIT = 30.0  # s for the watcher to see the motion node's first state
STOPPED_GIVE_UP = 5.0  # s of continuous "stopped" after which the run ends (not reached)


@dataclass
class RunOptions:
    """Settings of ``ppc run`` (seconds, metres), checked when built (LaunchError naming the option)."""

    dataset: str
    target: tuple[float, float, float] = DEFAULT_TARGET
    frames: str | None = None
    rate: float | None = None
    loop: bool = False
    linger: bool = True  # keep the last frame's obstacles alive until the motion ends
    timeout: float = 60.0
    rerun: str | None = None
    prefix: str = "ppc"
    robot_pose: tuple[float, float, float] | None = None
    hold_timeout: float = 1.0
    plot: str | None = None
    perception_args: list[str] = field(default_factory=list)
    motion_args: list[str] = field(default_factory=list)
    workdir: str | None = None  # keep node logs and summaries here (default: a temporary directory)
    target_above: tuple[str, float] | None = None  # (object id, height m): resolved on the live set
    target_near: tuple[float, float, float] | None = None  # above the object nearest to this point
    target_height: float = targets.DEFAULT_HEIGHT  # m, with target_near
    progress: bool = False  # a progress line on stderr when it is a terminal

    def __post_init__(self) -> None:
        x, y, z = vector("--target", self.target, LaunchError, 3).tolist()
        self.target = (x, y, z)
        number("--timeout", self.timeout, LaunchError, positive=True)
        number("--hold-timeout", self.hold_timeout, LaunchError, minimum=0.0)
        if self.rate is not None:
            number("--rate", self.rate, LaunchError, positive=True)
        if self.target_above is not None and self.target_near is not None:
            raise LaunchError("--target-above and --target-near: give one of them")
        if self.target_above is not None:
            number("--target-above HEIGHT", self.target_above[1], LaunchError, positive=True)
        if self.target_near is not None:
            vector("--target-near", self.target_near, LaunchError, 3)
        number("--target-near HEIGHT", self.target_height, LaunchError, positive=True)
        if self.robot_pose is not None:
            vector("--robot-pose", self.robot_pose, LaunchError, 3)
        if not Path(self.dataset).exists():
            raise LaunchError(f"{self.dataset}: no such dataset (a folder, a TUM RGB-D folder or a bag)")

    @property
    def target_from_obstacles(self) -> bool:
        return self.target_above is not None or self.target_near is not None


@dataclass
class RunPlan:
    """What a run was set up with: folders, endpoints, the recording sink and the two command lines."""

    work: Path
    endpoints: tuple[str, str]  # perception, motion
    recording_id: str
    out_rrd: Path | None
    parts: list[Path]
    perception_argv: list[str]
    motion_argv: list[str]


def plan_run(opts: RunOptions) -> RunPlan:
    """Check the output paths and the recording sink, then build both command lines."""
    if opts.plot:
        writable_file(opts.plot, "--plot", LaunchError)
    work = (
        writable_dir(opts.workdir, "--workdir", LaunchError)
        if opts.workdir
        else Path(tempfile.mkdtemp(prefix="ppc-run-"))
    )
    kind, arg = check_spec(opts.rerun)
    ep_p, ep_m = (f"tcp/127.0.0.1:{p}" for p in free_ports(2))
    rid = uuid.uuid4().hex
    child_spec = {"perception": "off", "motion": "off"}
    parts: list[Path] = []
    if kind == "save":
        parts = [work / f"{node}.rrd" for node in child_spec]
        child_spec = {node: f"save:{part}" for node, part in zip(child_spec, parts)}
    elif kind == "connect":
        child_spec = {n: f"connect:{arg}" if arg else "connect" for n in child_spec}
    elif kind == "spawn":
        child_spec = {n: "connect" for n in child_spec}  # the parent spawns one viewer for both
    common = ["--prefix", opts.prefix, "--epoch", repr(time.time()), "--recording-id", rid]
    perception = ppc_command(
        "perception-node", "--dataset", opts.dataset, "--listen", ep_p, "--connect", ep_m,
        "--rerun", child_spec["perception"], "--summary", str(work / "perception.json"), *common,
    )  # fmt: skip
    perception += ["--frames", opts.frames] if opts.frames else []
    perception += ["--rate", repr(opts.rate)] if opts.rate else []
    perception += ["--loop"] if opts.loop else []
    perception += ["--linger", "inf" if opts.linger else "0"]
    perception += ["--robot-pose", *map(repr, opts.robot_pose)] if opts.robot_pose else []
    motion = ppc_command(
        "motion-node", "--listen", ep_m, "--connect", ep_p,
        "--rerun", child_spec["motion"], "--summary", str(work / "motion.json"), "--exit-when-reached",
        "--duration", repr(opts.timeout), "--hold-timeout", repr(opts.hold_timeout), *common,
    )  # fmt: skip
    if not opts.target_from_obstacles:
        motion += ["--target", *map(repr, opts.target)]
    return RunPlan(
        work, (ep_p, ep_m), rid, Path(arg) if kind == "save" and arg else None, parts,
        perception + opts.perception_args, motion + opts.motion_args,
    )  # fmt: skip


def _spawn_viewer(opts: RunOptions, plan: RunPlan) -> None:
    """``--rerun spawn``: one viewer for both processes, on Rerun's default port, with the layout."""
    if check_spec(opts.rerun)[0] == "spawn":
        open_recording("spawn", recording_id=plan.recording_id).close()


def supervise(
    opts: RunOptions, plan: RunPlan, bus: Bus, watcher: Watcher, say: Callable[[str], None]
) -> Outcome:
    """Start both nodes, watch until the run ends (see the module docstring), stop both."""
    nodes: list[NodeProcess] = []
    sender = TargetSender(opts, bus, watcher, say)
    progress = ProgressLine(enabled=opts.progress)
    out = Outcome({})
    t0 = time.monotonic()
    try:
        motion = NodeProcess("motion", plan.motion_argv, plan.work / "motion.log")
        nodes.append(motion)
        # perception only once the watcher sees the motion's states: the arm waits at its start for a
        # first obstacle set, so the path (and the figure) begins where the arm does
        deadline = time.monotonic() + FIRST_STATE_WAIT
        while watcher.last_state() is None and motion.alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        perception = NodeProcess("perception", plan.perception_argv, plan.work / "perception.log")
        nodes.append(perception)
        say(
            f"motion node pid {motion.proc.pid}, perception node pid {perception.proc.pid} (logs in {plan.work})"
        )
        try:
            out.ended, out.refused = _watch(opts, motion, perception, sender, watcher, progress, t0)
        except LaunchError as exc:  # the target could not be taken from the obstacle set
            out.refused = str(exc)
        except KeyboardInterrupt:  # Ctrl-C: stop both cleanly and still summarise what happened
            out.ended = "interrupted"
        finally:
            progress.close()
        out.codes = {n.name: n.stop() for n in reversed(nodes)}
    finally:
        for n in nodes:
            n.kill()
    for n in nodes:
        out.messages[n.name] = n.problems()
        if out.codes.get(n.name) not in (0, -2, 130, None):
            say(f"{n.name} node ended with exit {out.codes[n.name]}:")
            for line in out.messages[n.name]:
                say(f"  {line}")
            if out.codes[n.name] == 2 and not out.refused:
                out.refused = "; ".join(n.problems(2))
    out.resolved_target, out.target_object = sender.target, sender.object
    return out


def _watch(opts: RunOptions, motion: NodeProcess, perception: NodeProcess, sender: TargetSender,
           watcher: Watcher, progress: ProgressLine, t0: float) -> tuple[str, str]:  # fmt: skip
    """The watching loop; returns (why the parent ended the run, a refusal) or ("", "")."""
    deadline = t0 + opts.timeout + 30.0  # the motion node stops itself at its --duration
    perception_done_at: float | None = None
    stopped_since: float | None = None
    while motion.alive():
        now = time.monotonic()
        if now > deadline:
            return f"no end after {opts.timeout + 30:.0f} s", ""
        sender.poll()
        progress.update(watcher, now - t0)
        if not perception.alive() and perception_done_at is None:
            perception_done_at = now
            if perception.proc.returncode not in (0, None):
                return "", ""  # reported with its messages by supervise
        # without linger the data's end is the run's end, once the motion has noticed it
        if perception_done_at is not None and now - perception_done_at > opts.hold_timeout + 0.5:
            return "the data ended", ""
        state = watcher.last_state()
        if state is not None and state.status == "stopped":
            stopped_since = stopped_since or now
            if now - stopped_since > STOPPED_GIVE_UP:
                return f"stopped for {STOPPED_GIVE_UP:.0f} s: {state.detail}", ""
        else:
            stopped_since = None
        time.sleep(0.05)
    return "", ""


def run_pipeline(
    opts: RunOptions,
    log: Callable[[str], None] | None = None,
    on_summary: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run both nodes until the run ends (module docstring); returns the run summary. ``on_summary``
    sees it before the figure is drawn (so a failing figure cannot lose the results)."""
    say = log or (lambda msg: print(f"ppc run: {msg}", file=sys.stderr, flush=True))
    plan = plan_run(opts)
    _spawn_viewer(opts, plan)
    bus = Bus(zenoh_config([], list(plan.endpoints)), Keys(opts.prefix), "run")
    t0 = time.monotonic()
    try:
        watcher = Watcher(bus)
        outcome = supervise(opts, plan, bus, watcher, say)
    finally:
        bus.close()
    summary = summarize_run(opts, plan, outcome, time.monotonic() - t0)
    if not summary["reached"] and all(c in (0, -2, 130) for c in outcome.codes.values()):
        for lines in outcome.messages.values():  # why it did not reach, on the terminal
            for line in lines[-3:]:
                say(f"  {line}")
    if plan.out_rrd is not None:
        summary["recording"] = _merge(plan, summary, watcher, say)
    if on_summary is not None:
        on_summary(summary)
    if opts.plot:
        _plot(opts.plot, opts, summary, watcher)
    return summary


def _plot(out: str, opts: RunOptions, summary: dict[str, Any], watcher: Watcher) -> Path:
    """The run's figure: every obstacle seen (with its presence window), the path, the events."""
    path, times = watcher.path(), watcher.times()
    if not len(path):
        raise LaunchError(f"--plot {out}: the motion node sent no state, nothing to draw")
    obstacles, events = watcher.figure_data()
    target = np.asarray(summary["target"], dtype=float)
    result = "reached" if summary["reached"] else f"not reached ({summary['status']})"
    title = (
        f"ppc run {Path(opts.dataset).name}: {result}, final distance {summary['final_distance']:.3f} m"
        + (f", target above {summary['target_object']}" if summary.get("target_object") else "")
    )
    return save_run_figure_of(out, title, obstacles, {"ppc": (times, path)}, path[0], [(0.0, target)], events)


def _merge(
    plan: RunPlan, summary: dict[str, Any], watcher: Watcher, say: Callable[[str], None]
) -> str | None:
    """The parent's part (summary, start marker) merged with the nodes' parts into one file."""
    from pipeline.recording import CLEARANCE_MIN, START

    assert plan.out_rrd is not None
    try:
        part = plan.work / "run.rrd"
        with open_recording(f"save:{part}", recording_id=plan.recording_id) as rec:
            rec.log_summary(summary | {"recording": str(plan.out_rrd)})
            path = watcher.path()
            if len(path):
                rec.log_point(START, path[0], color=[30, 160, 60], radius=0.015, static=True)
            rec.name_series(CLEARANCE_MIN, "tool: min over obstacles of level - 1", [200, 40, 40])
        merge_recordings([p for p in plan.parts if p.exists()] + [part], plan.out_rrd)
        return str(plan.out_rrd)
    except Exception as exc:  # a broken part must not lose the summary
        say(f"could not merge the recording: {exc}")
        return None


__all__ = [
    "DEFAULT_TARGET",
    "LaunchError",
    "NodeProcess",
    "Outcome",
    "RunOptions",
    "RunPlan",
    "exit_code",
    "format_run_summary",
    "free_ports",
    "plan_run",
    "ppc_command",
    "run_pipeline",
    "summarize_run",
    "supervise",
]
