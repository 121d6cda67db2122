"""Zenoh sessions: configuration, publishing, subscribing, late-joiner queryables, liveliness.

Default configuration (no ``--zenoh-config``): peer mode, multicast scouting off, explicit TCP
endpoints on 127.0.0.1. Each node listens on its own port and connects to the other's; connections
are retried in the background, so nodes start and restart in any order:

    perception  listens tcp/127.0.0.1:7450, connects tcp/127.0.0.1:7451
    motion      listens tcp/127.0.0.1:7451, connects tcp/127.0.0.1:7450
    others      listen on nothing, connect to both

``--zenoh-config FILE`` (JSON5, Zenoh's own format) replaces the defaults, e.g. to connect to a router
on another machine; multicast scouting is still forced off. ``--listen``/``--connect`` given on the
command line are applied on top.

A :class:`Bus` owns one session and everything declared on it; :meth:`Bus.close` undeclares them
all and closes the session (a callback subscriber left declared keeps the process alive).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pipeline.errors import BusError
from pipeline.protocol import Keys

PERCEPTION_PORT = 7450
MOTION_PORT = 7451
DEFAULT_ENDPOINTS: dict[str, tuple[list[str], list[str]]] = {
    "perception": ([f"tcp/127.0.0.1:{PERCEPTION_PORT}"], [f"tcp/127.0.0.1:{MOTION_PORT}"]),
    "motion": ([f"tcp/127.0.0.1:{MOTION_PORT}"], [f"tcp/127.0.0.1:{PERCEPTION_PORT}"]),
}
OTHER_ENDPOINTS: tuple[list[str], list[str]] = (
    [],
    [f"tcp/127.0.0.1:{PERCEPTION_PORT}", f"tcp/127.0.0.1:{MOTION_PORT}"],
)


def _check_endpoint(e: str) -> str:
    proto, sep, rest = e.partition("/")
    if not sep or not proto or ":" not in rest:
        raise BusError(f"endpoint {e!r}: expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7450")
    return e


def zenoh_config(
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    config_file: str | Path | None = None,
) -> Any:
    """A ``zenoh.Config``: from ``config_file`` (JSON5) if given, else peer mode with the endpoints
    given; multicast scouting off in every case."""
    import zenoh

    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise BusError(f"--zenoh-config {path}: file not found")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise BusError(f"--zenoh-config {path}: {exc}") from exc
    else:
        config = zenoh.Config()
        config.insert_json5("mode", '"peer"')
        # no endpoint given: listen nowhere (Zenoh's own default is every interface)
        config.insert_json5("listen/endpoints", json.dumps([_check_endpoint(e) for e in (listen or [])]))
        config.insert_json5("connect/endpoints", json.dumps([_check_endpoint(e) for e in (connect or [])]))
    if config_file is not None:
        if listen:
            config.insert_json5("listen/endpoints", json.dumps([_check_endpoint(e) for e in listen]))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps([_check_endpoint(e) for e in connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every node shares: --prefix, --listen, --connect, --zenoh-config."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--prefix", default="ppc", help="key expression prefix (default: ppc)")
    g.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="listen endpoint, e.g. tcp/127.0.0.1:7450 (repeatable)",
    )
    g.add_argument("--connect", action="append", metavar="ENDPOINT", help="connect endpoint (repeatable)")
    g.add_argument(
        "--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration (e.g. a router on another machine)"
    )


def bus_from_args(args: argparse.Namespace, node: str, *, alive: bool = True) -> Bus:
    """Open the Bus of ``node`` from :func:`add_bus_arguments` options, with the node's defaults
    (``alive=False``: the node declares its token itself when ready, :meth:`Bus.declare_alive`)."""
    listen, connect = DEFAULT_ENDPOINTS.get(node, OTHER_ENDPOINTS)
    if args.zenoh_config:
        listen, connect = [], []
    listen = args.listen if args.listen is not None else listen
    connect = args.connect if args.connect is not None else connect
    config = zenoh_config(listen, connect, args.zenoh_config)
    return Bus(config, Keys(args.prefix), node, alive=alive)


def _log_error(where: str, exc: BaseException) -> None:
    print(f"ppc: {where}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)


class Bus:
    """One Zenoh session of a node, with a liveliness token ``<prefix>/alive/<node>``.

    The token means "ready": with ``alive=False`` it is declared only by :meth:`declare_alive`,
    which a node calls once its subscribers and queryables are up (a message sent when the token
    appears is then never lost). Callbacks run on Zenoh's threads: keep them short (copy the
    payload, hand it over); an exception in a callback is printed and swallowed so one bad message
    never stops delivery."""

    def __init__(self, config: Any, keys: Keys, node: str, *, alive: bool = True) -> None:
        import zenoh

        self.keys = keys
        self.node = node
        try:
            self.session = zenoh.open(config)
        except Exception as exc:
            raise BusError(f"zenoh session for {node}: {exc} (is the listen port already used?)") from exc
        self._declared: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._alive = False
        self.callback_priority = 0  # > 0: subscriber callbacks run at this SCHED_FIFO priority
        self._raised: set[int] = set()
        if alive:
            self.declare_alive()

    def declare_alive(self) -> None:
        """Declare the node's liveliness token (idempotent): call it when the node is ready."""
        if not self._alive:
            self._alive = True
            self.declare_token(self.keys.alive(self.node))

    def declare_token(self, key: str) -> None:
        """A liveliness token on ``key``, undeclared by :meth:`close` (or when the process dies)."""
        self._declared.append(self.session.liveliness().declare_token(key))

    def tokens(self, key: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching ``key`` present now."""
        return sorted(
            str(r.ok.key_expr)
            for r in self.session.liveliness().get(key, timeout=timeout)
            if r.ok is not None
        )

    # -- publish / subscribe ----------------------------------------------------------------------
    def publisher(self, key: str, *, express: bool = True) -> Any:
        """A declared publisher (cached per key). ``express`` sends without batching: lower latency."""
        import zenoh

        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(
                    key, express=express, congestion_control=zenoh.CongestionControl.DROP
                )
                self._publishers[key] = pub
                self._declared.append(pub)
            return pub

    def put(self, key: str, payload: bytes, *, block: bool = False) -> None:
        """Publish ``payload`` on ``key``. By default through the key's publisher, which drops the
        sample when Zenoh's queue is full (the newest matters, not each one); ``block``: wait for
        room instead, so that every sample of a burst is sent (a client counting each message)."""
        if block:
            import zenoh

            self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        else:
            self.publisher(key).put(payload)

    def wait_subscribed(self, key: str, timeout: float = 10.0) -> bool:
        """Block until some subscriber matches ``key`` (True) or ``timeout`` seconds pass (False).

        A subscription takes a moment to reach the publisher; samples put before are not delivered."""
        pub = self.publisher(key)
        deadline = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def _raise_thread(self) -> None:
        """Zenoh's delivery thread to SCHED_FIFO at ``callback_priority`` (once per thread): a
        callback preempted by another process while it holds the GIL would stall a real-time loop
        of this process for a whole scheduler slice (priority inversion)."""
        import os

        self._raised.add(threading.get_ident())
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.callback_priority))
        except (AttributeError, PermissionError, OSError):
            pass  # not allowed: the callbacks run at normal priority

    def subscribe(self, key: str, callback: Callable[[bytes, str], None]) -> Any:
        """Call ``callback(payload, key)`` for every sample on ``key`` (wildcards allowed)."""

        def on_sample(sample: Any) -> None:
            if self.callback_priority > 0 and threading.get_ident() not in self._raised:
                self._raise_thread()
            try:
                callback(sample.payload.to_bytes(), str(sample.key_expr))
            except Exception as exc:  # never let a bad message kill Zenoh's delivery thread
                _log_error(f"subscriber {key}", exc)

        sub = self.session.declare_subscriber(key, on_sample)
        self._declared.append(sub)
        return sub

    # -- late joiners -----------------------------------------------------------------------------
    def serve_latest(self, key: str, latest: Callable[[], bytes | None]) -> Any:
        """Answer queries on ``key`` with ``latest()`` (no reply while it is None)."""

        def on_query(query: Any) -> None:
            try:
                payload = latest()
                if payload is not None:
                    query.reply(key, payload)
            except Exception as exc:
                _log_error(f"queryable {key}", exc)

        q = self.session.declare_queryable(key, on_query, complete=True)
        self._declared.append(q)
        return q

    def get(self, key: str, timeout: float = 1.0) -> list[bytes]:
        """Payloads of every reply to a query on ``key`` within ``timeout`` seconds."""
        out: list[bytes] = []
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    # -- liveliness -------------------------------------------------------------------------------
    def watch_alive(self, callback: Callable[[str, bool], None]) -> Any:
        """Call ``callback(node, alive)`` when a node's token appears or disappears (current ones too)."""
        import zenoh

        prefix = self.keys.alive("x")[:-1]

        def on_sample(sample: Any) -> None:
            try:
                name = str(sample.key_expr)[len(prefix) :]
                callback(name, sample.kind == zenoh.SampleKind.PUT)
            except Exception as exc:
                _log_error("liveliness", exc)

        sub = self.session.liveliness().declare_subscriber(self.keys.alive_all, on_sample, history=True)
        self._declared.append(sub)
        return sub

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]) -> Any:
        """Call ``callback(token key, alive)`` when a token matching ``key`` appears or disappears
        (the present ones too)."""
        import zenoh

        def on_sample(sample: Any) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception as exc:
                _log_error("liveliness", exc)

        sub = self.session.liveliness().declare_subscriber(key, on_sample, history=True)
        self._declared.append(sub)
        return sub

    def alive_nodes(self, timeout: float = 1.0) -> list[str]:
        """Names of the nodes whose liveliness token is present now."""
        prefix = self.keys.alive("x")[:-1]
        names = []
        for reply in self.session.liveliness().get(self.keys.alive_all, timeout=timeout):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr)[len(prefix) :])
        return sorted(names)

    def wait_for(self, node: str, timeout: float = 10.0) -> bool:
        """Block until ``node`` is alive (True) or ``timeout`` seconds pass (False)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if node in self.alive_nodes(timeout=min(0.5, max(0.05, deadline - time.monotonic()))):
                return True
            time.sleep(0.05)
        return False

    # -- lifetime ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Undeclare everything, then close the session (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            declared, self._declared = self._declared, []
            self._publishers.clear()
        for entity in reversed(declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with a dying session: nothing left to release
                pass
        try:
            self.session.close()
        except Exception as exc:
            _log_error(f"closing session of {self.node}", exc)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
