"""Shared helpers for the pipeline tests: free loopback ports, child processes that are always reaped."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 right now."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


class Procs:
    """Start child processes (python -m ... from the repo) and make sure every one is gone at the end."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(
        self, *args: str, env: dict[str, str] | None = None, stdin: int | None = None
    ) -> subprocess.Popen[str]:
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        p = subprocess.Popen(
            [sys.executable, *args],
            cwd=REPO,
            env=full_env,
            stdin=stdin,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.procs.append(p)
        return p

    def stop(
        self, p: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 10.0
    ) -> tuple[int, str, str]:
        if p.poll() is None:
            p.send_signal(sig)
        try:
            out, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
            raise AssertionError(
                f"process {p.args} did not stop within {timeout} s; stderr:\n{err}"
            ) from None
        return p.returncode, out, err

    def cleanup(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.fixture
def procs() -> Iterator[Procs]:
    ps = Procs()
    yield ps
    ps.cleanup()


@pytest.fixture
def ports() -> object:
    """``ports(n)``: n free loopback ports."""
    return free_ports


@pytest.fixture
def nowhere() -> Iterator[int]:
    """A loopback port bound by this test and not listening, for the whole test: a node told to
    connect there is refused, and no other test's node can take it (a neighbouring port might be
    another test's, and join the two tests' networks)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    yield s.getsockname()[1]
    s.close()
