"""Run perception and motion as two OS processes over Zenoh on loopback (``ppc run``).

The parent picks free loopback ports, starts ``ppc perception-node`` and ``ppc motion-node`` with
explicit endpoints, a shared recording id and a shared time origin, watches ``<prefix>/state`` and
``<prefix>/obstacles`` with its own session, stops both cleanly (SIGINT, then SIGKILL after a
grace period), merges their recording parts into one file and returns one summary.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.bus import Bus, zenoh_config
from pipeline.errors import LaunchError
from pipeline.protocol import Keys, ObstacleSet, ProtocolError, State
from pipeline.recording import merge_recordings, open_recording, parse_spec

# base frame, metres: across the table in front of the arm, beside the objects, 20 cm above the table
DEFAULT_TARGET = (0.45, -0.35, 0.2)


def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def ppc_command(*args: str) -> list[str]:
    """The command line of a ``ppc`` sub-command run with this interpreter."""
    return [sys.executable, "-m", "pipeline.cli", *args]


class NodeProcess:
    """A child ``ppc`` process; :meth:`stop` sends SIGINT and waits, then kills."""

    def __init__(self, name: str, argv: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.name = name
        self.argv = argv
        self.log_path = log
        self._log = open(log, "w")
        self.proc = subprocess.Popen(
            argv, stdout=subprocess.DEVNULL, stderr=self._log, env={**os.environ, **(env or {})}
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL: a crash, as the fault tests need."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stderr(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")


@dataclass
class RunOptions:
    """Settings of ``ppc run`` (seconds, metres)."""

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


class Watcher:
    """The parent's view of the run: states (path, statuses) and the latest obstacle set."""

    def __init__(self, bus: Bus) -> None:
        self.states: list[State] = []
        self.latest_set: ObstacleSet | None = None
        self.sets = 0
        self._lock = threading.Lock()
        bus.subscribe(bus.keys.state, self._on_state)
        bus.subscribe(bus.keys.obstacles, self._on_obstacles)

    def _on_state(self, payload: bytes, key: str) -> None:
        try:
            s = State.from_bytes(payload)
        except ProtocolError:
            return
        with self._lock:
            self.states.append(s)

    def _on_obstacles(self, payload: bytes, key: str) -> None:
        try:
            msg = ObstacleSet.from_bytes(payload)
        except ProtocolError:
            return
        with self._lock:
            self.latest_set = msg
            self.sets += 1

    def path(self) -> np.ndarray:
        with self._lock:
            return np.array([s.ee_position for s in self.states]).reshape(-1, 3)


def run_pipeline(opts: RunOptions, log: Any = None) -> dict[str, Any]:
    """Run both nodes until the motion reaches the target, the data ends (without linger) or the
    timeout passes; returns the run summary (keys as ``ppc run --json``)."""
    say = log or (lambda msg: print(f"ppc run: {msg}", file=sys.stderr, flush=True))
    work = Path(opts.workdir) if opts.workdir else Path(tempfile.mkdtemp(prefix="ppc-run-"))
    work.mkdir(parents=True, exist_ok=True)
    pp, pm = free_ports(2)
    ep_p, ep_m = f"tcp/127.0.0.1:{pp}", f"tcp/127.0.0.1:{pm}"
    epoch = time.time()
    rid = uuid.uuid4().hex
    kind, arg = parse_spec(opts.rerun)
    out_rrd = Path(arg) if kind == "save" else None
    if out_rrd is not None and not out_rrd.resolve().parent.is_dir():
        raise LaunchError(f"--rerun save:{arg}: directory {out_rrd.parent} does not exist")
    parts: list[Path] = []
    child_spec = {"perception": "off", "motion": "off"}
    if kind == "save":
        for node in child_spec:
            part = work / f"{node}.rrd"
            parts.append(part)
            child_spec[node] = f"save:{part}"
    elif kind == "connect":
        child_spec = {n: f"connect:{arg}" if arg else "connect" for n in child_spec}
    elif kind == "spawn":
        import rerun as rr

        rr.spawn(connect=False)  # one viewer for both processes, on Rerun's default port
        child_spec = {n: "connect" for n in child_spec}

    common = ["--prefix", opts.prefix, "--epoch", repr(epoch), "--recording-id", rid]
    perception_argv = ppc_command(
        "perception-node", "--dataset", opts.dataset, "--listen", ep_p, "--connect", ep_m,
        "--rerun", child_spec["perception"], "--summary", str(work / "perception.json"), *common,
    )  # fmt: skip
    if opts.frames:
        perception_argv += ["--frames", opts.frames]
    if opts.rate:
        perception_argv += ["--rate", repr(opts.rate)]
    if opts.loop:
        perception_argv += ["--loop"]
    if opts.linger:
        perception_argv += ["--linger", "inf"]
    if opts.robot_pose:
        perception_argv += ["--robot-pose", *map(repr, opts.robot_pose)]
    perception_argv += opts.perception_args
    motion_argv = ppc_command(
        "motion-node", "--target", *map(repr, opts.target), "--listen", ep_m, "--connect", ep_p,
        "--rerun", child_spec["motion"], "--summary", str(work / "motion.json"), "--exit-when-reached",
        "--duration", repr(opts.timeout), "--hold-timeout", repr(opts.hold_timeout), *common,
    )  # fmt: skip
    motion_argv += opts.motion_args

    keys = Keys(opts.prefix)
    bus = Bus(zenoh_config([], [ep_p, ep_m]), keys, "run")
    watcher = Watcher(bus)
    nodes: list[NodeProcess] = []
    t0 = time.monotonic()
    try:
        motion = NodeProcess("motion", motion_argv, work / "motion.log")
        nodes.append(motion)
        perception = NodeProcess("perception", perception_argv, work / "perception.log")
        nodes.append(perception)
        say(f"motion node pid {motion.proc.pid}, perception node pid {perception.proc.pid} (logs in {work})")
        deadline = t0 + opts.timeout + 30.0  # the motion node stops itself at its --duration
        perception_done_at: float | None = None
        try:
            while motion.alive() and time.monotonic() < deadline:
                if not perception.alive() and perception_done_at is None:
                    perception_done_at = time.monotonic()
                    say(f"perception node ended (exit {perception.proc.returncode})")
                # without linger the data's end is the run's end, once the motion has noticed it
                if (
                    perception_done_at is not None
                    and time.monotonic() - perception_done_at > opts.hold_timeout + 0.5
                ):
                    break
                time.sleep(0.05)
        except KeyboardInterrupt:  # Ctrl-C: stop both cleanly and still summarise what happened
            say("interrupted; stopping the nodes")
        codes = {n.name: n.stop() for n in reversed(nodes)}
    finally:
        for n in nodes:
            n.kill()
        bus.close()
    elapsed = time.monotonic() - t0
    motion_s = _read_json(work / "motion.json")
    perception_s = _read_json(work / "perception.json")
    if motion_s is None:
        raise LaunchError(
            f"the motion node left no summary (exit {codes.get('motion')}):\n{_tail(work / 'motion.log')}"
        )
    if perception_s is None:
        raise LaunchError(
            f"the perception node left no summary (exit {codes.get('perception')}):\n{_tail(work / 'perception.log')}"
        )

    min_level = motion_s.get("min_level", {})
    summary: dict[str, Any] = {
        "dataset": opts.dataset,
        "frames": perception_s["frames"],
        "obstacles_per_frame": perception_s["obstacles_per_frame"],
        "obstacle_sets_published": perception_s["published"],
        "obstacle_sets_applied": motion_s["obstacle_sets_applied"],
        "reached": motion_s["reached"],
        "status": motion_s["status"],
        "detail": motion_s["detail"],
        "final_distance": motion_s["final_distance"],
        "final_ee": motion_s["final_ee"],
        "target": list(opts.target),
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
        "exit_codes": codes,
        "recording": None,
        "plot": None,
    }
    if out_rrd is not None:
        try:
            part = work / "run.rrd"
            with open_recording(f"save:{part}", recording_id=rid) as rec:
                rec.log_summary(summary | {"recording": str(out_rrd)})
            merge_recordings([p for p in parts if p.exists()] + [part], out_rrd)
            summary["recording"] = str(out_rrd)
        except Exception as exc:  # a broken part must not lose the summary
            say(f"could not merge the recording: {exc}")
    if opts.plot:
        summary["plot"] = str(_plot(opts, watcher, summary))
    return summary


def _plot(opts: RunOptions, watcher: Watcher, summary: dict[str, Any]) -> Path:
    from pipeline.evaluation.plots import save_path_figure

    path = watcher.path()
    obstacles = (
        []
        if watcher.latest_set is None
        else [(o.id, o.shape) for o in watcher.latest_set.obstacles if o.id != "table"]
    )
    start = path[0] if len(path) else np.zeros(3)
    title = f"ppc run {Path(opts.dataset).name}: {'reached' if summary['reached'] else summary['status']}, final distance {summary['final_distance']:.3f} m"
    return save_path_figure(
        opts.plot,
        title,
        obstacles,
        {"ppc": path if len(path) else start[None]},
        start,
        np.asarray(opts.target),
    )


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
    """The summary a person reads."""
    lat = s["latency_ms_median"]
    lines = [
        f"frames: {s['frames']}  obstacles per frame: {s['obstacles_per_frame']}",
        f"reached: {'yes' if s['reached'] else 'no'} ({s['status']}{': ' + s['detail'] if s['detail'] else ''}), "
        f"final distance {s['final_distance']:.4f} m",
        f"penetrated: {'YES' if s['penetrated'] else 'no'}, minimum clearance level: "
        + ("-" if s["min_clearance_level"] is None else f"{s['min_clearance_level']:.3f} (1 = surface)"),
        "latency perception -> motion: "
        + ("-" if lat is None else f"median {lat:.2f} ms, p99 {s['latency_ms_p99']:.2f} ms"),
        f"rejected messages: {s['rejected_messages']}, missed 1 kHz deadlines: {s['missed_deadlines']}/{s['cycles']}",
        f"recording: {s['recording'] or '-'}" + (f"  plot: {s['plot']}" if s.get("plot") else ""),
        f"duration: {s['duration']:.1f} s",
    ]
    return "\n".join(lines)


__all__ = [
    "DEFAULT_TARGET",
    "LaunchError",
    "NodeProcess",
    "RunOptions",
    "format_run_summary",
    "free_ports",
    "ppc_command",
    "run_pipeline",
]
