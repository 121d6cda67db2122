"""Zenoh sessions on loopback: real sessions, real processes, ports chosen free per test."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from pipeline.bus import Bus, BusError, zenoh_config
from pipeline.protocol import Keys


def _pair(ports, prefix: str = "ppc") -> tuple[Bus, Bus, list[int]]:
    p = ports(2)
    a = Bus(zenoh_config([f"tcp/127.0.0.1:{p[0]}"], [f"tcp/127.0.0.1:{p[1]}"]), Keys(prefix), "perception")
    b = Bus(zenoh_config([f"tcp/127.0.0.1:{p[1]}"], [f"tcp/127.0.0.1:{p[0]}"]), Keys(prefix), "motion")
    return a, b, p


def _wait(cond, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_config_defaults_multicast_off_and_explicit_endpoints(tmp_path: Path) -> None:
    c = zenoh_config(["tcp/127.0.0.1:7450"], ["tcp/127.0.0.1:7451"])
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7450"]
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7451"]
    # a file that asks for multicast still gets it off; command-line endpoints win
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "client", // a router elsewhere\n connect: { endpoints: ["tcp/192.0.2.1:7447"] },\n scouting: { multicast: { enabled: true } } }'
    )
    c = zenoh_config(None, None, f)
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/192.0.2.1:7447"]
    c = zenoh_config(None, ["tcp/127.0.0.1:9"], f)
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]


def test_config_errors_name_the_file_or_endpoint(tmp_path: Path) -> None:
    with pytest.raises(BusError, match="missing.json5: file not found"):
        zenoh_config(config_file=tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(BusError, match="bad.json5"):
        zenoh_config(config_file=bad)
    with pytest.raises(BusError, match="'127.0.0.1:7450'"):
        zenoh_config(["127.0.0.1:7450"])


def test_publish_subscribe_query_and_liveliness(ports) -> None:
    a, b, _ = _pair(ports, "t1")
    try:
        got: list[tuple[bytes, str]] = []
        seen: list[tuple[str, bool]] = []
        b.subscribe("t1/obstacles", lambda p, k: got.append((p, k)))
        b.watch_alive(lambda n, alive: seen.append((n, alive)))
        latest = {"v": None}
        a.serve_latest("t1/obstacles", lambda: latest["v"])
        assert b.wait_for("perception", 5.0)
        assert _wait(lambda: ("perception", True) in seen)
        assert b.get("t1/obstacles", timeout=1.0) == []  # nothing published yet: no reply
        assert a.wait_subscribed("t1/obstacles", 5.0)
        for i in range(3):
            latest["v"] = f"set {i}".encode()
            a.put("t1/obstacles", latest["v"])
        assert _wait(lambda: len(got) == 3)
        assert got[-1] == (b"set 2", "t1/obstacles")
        assert b.get("t1/obstacles", timeout=1.0) == [b"set 2"]
        # a raising callback does not stop delivery
        boom: list[int] = []

        def bad(p: bytes, k: str) -> None:
            boom.append(1)
            raise RuntimeError("bad callback")

        b.subscribe("t1/target", bad)
        assert a.wait_subscribed("t1/target", 5.0)
        a.put("t1/target", b"1")
        a.put("t1/target", b"2")
        assert _wait(lambda: len(boom) == 2)
        a.close()
        assert _wait(lambda: ("perception", False) in seen)
        assert b.alive_nodes(0.5) == ["motion"]
    finally:
        a.close()
        b.close()
    assert a.closed and b.closed
    b.close()  # idempotent


def test_port_in_use_is_a_bus_error(ports) -> None:
    (p,) = ports(1)
    a = Bus(zenoh_config([f"tcp/127.0.0.1:{p}"]), Keys(), "perception")
    try:
        with pytest.raises(BusError, match="motion"):
            Bus(zenoh_config([f"tcp/127.0.0.1:{p}"]), Keys(), "motion")
    finally:
        a.close()


CHILD = """
import sys, time
from pipeline.bus import Bus, zenoh_config
from pipeline.protocol import Keys
listen, connect, mode = sys.argv[1], sys.argv[2], sys.argv[3]
bus = Bus(zenoh_config([listen], [connect]), Keys("t2"), "child")
bus.subscribe("t2/ping", lambda p, k: bus.put("t2/pong", p))  # a callback subscriber
bus.serve_latest("t2/latest", lambda: b"from child")
print("ready", flush=True)
if mode == "close":
    sys.stdin.readline()
    bus.close()  # then main returns: the process must exit
else:
    while True:
        time.sleep(1)
"""


def test_two_processes_and_clean_exit(ports, procs) -> None:
    p = ports(2)
    me = Bus(zenoh_config([f"tcp/127.0.0.1:{p[0]}"], [f"tcp/127.0.0.1:{p[1]}"]), Keys("t2"), "parent")
    try:
        pongs: list[bytes] = []
        seen: list[tuple[str, bool]] = []
        me.subscribe("t2/pong", lambda b, k: pongs.append(b))
        me.watch_alive(lambda n, alive: seen.append((n, alive)))
        child = procs.start(
            "-c", CHILD, f"tcp/127.0.0.1:{p[1]}", f"tcp/127.0.0.1:{p[0]}", "close", stdin=subprocess.PIPE
        )
        assert child.stdout.readline().strip() == "ready"
        assert me.wait_for("child", 10.0)
        assert _wait(lambda: (me.put("t2/ping", b"hello"), bool(pongs))[1], 10.0)
        assert pongs[0] == b"hello"
        assert me.get("t2/latest") == [b"from child"]
        # closing the bus lets the process exit although a callback subscriber was declared
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.wait(timeout=10) == 0
        assert _wait(lambda: ("child", False) in seen)

        # a killed process: its liveliness token disappears when the OS closes its socket
        seen.clear()
        child = procs.start("-c", CHILD, f"tcp/127.0.0.1:{p[1]}", f"tcp/127.0.0.1:{p[0]}", "forever")
        assert child.stdout.readline().strip() == "ready"
        assert _wait(lambda: ("child", True) in seen, 10.0)
        t0 = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=5)
        assert _wait(lambda: ("child", False) in seen, 10.0)
        assert time.monotonic() - t0 < 5.0
    finally:
        me.close()
