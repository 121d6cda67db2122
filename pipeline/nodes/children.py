"""The child processes of ``ppc run`` (and the pipeline benchmark): free loopback ports, the ``ppc``
command line of a sub-command, and a child ``ppc`` process stopped cleanly (SIGINT, then SIGKILL)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path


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
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def problems(self, n: int = 6) -> list[str]:
        """The node's own messages (``ppc <node>: ...``) and the last lines of a traceback, if any."""
        lines = [ln for ln in self.stderr().splitlines() if ln.strip()]
        own = [ln for ln in lines if ln.startswith(f"ppc {self.name}-node:") and "publishing on" not in ln]
        own = [ln for ln in own if "running at" not in ln]
        return (own or lines)[-n:]


__all__ = ["NodeProcess", "free_ports", "ppc_command"]
