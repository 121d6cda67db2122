"""A second client written only against docs/protocol.md (zenoh + json, no project imports in the
client), run against a real motion node: ready when alive, optional fields as null, the rejection
table, stale sets, loop figures and the target queryable."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from node_peer import motion_argv

CLIENT = textwrap.dedent(
    """
    import json, sys, time
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
    states, alive = [], []
    with zenoh.open(conf) as s:
        s.declare_subscriber("ppc/state", lambda x: states.append(json.loads(x.payload.to_bytes())))
        s.liveliness().declare_subscriber("ppc/alive/*", lambda x: alive.append(str(x.key_expr)), history=True)
        deadline = time.time() + 60
        while "ppc/alive/motion" not in alive and time.time() < deadline:
            time.sleep(0.001)
        table = {"id": "table", "center": [0.5, 0.0, -0.1], "semi_axes": [1.5, 1.5, 0.1], "m": 2,
                 "gain": 0.01, "eta": None, "rotation": None}
        good = {"schema": 1, "seq": 1, "frame": None, "stamp": None, "sent": time.time(), "obstacles": [table]}
        s.put("ppc/obstacles", json.dumps(good))      # once, as soon as the token appears
        s.put("ppc/target", json.dumps({"schema": 1, "position": [0.45, -0.35, 0.2], "orientation": None}))
        x = {"id": "x", "center": [0.5, 0.3, 0.3], "semi_axes": [0.05, 0.05, 0.05]}
        bad = [dict(x, id=["x"]), dict(x, id={"x": 1}), dict(x, m=300), dict(x, m=True), dict(x, appear_at=0),
               dict(x, eta=1e-20), dict(x, center=[1e200, 0, 0])]
        raws = [json.dumps(dict(good, seq=10 + i, obstacles=[table, o])) for i, o in enumerate(bad)]
        raws.append(json.dumps(dict(good, seq=20)).replace('"seq": 20', '"seq": 1e999'))
        raws.append(json.dumps(dict(good, seq=21)).replace('[0.5, 0.0, -0.1]', "[" + "9" * 400 + ", 0, 0]"))
        time.sleep(0.5)
        for raw in raws:
            good["seq"] += 1
            good["sent"] = time.time()
            s.put("ppc/obstacles", raw)
            time.sleep(0.05)
            s.put("ppc/obstacles", json.dumps(good))
        s.put("ppc/obstacles", json.dumps(dict(good, seq=99, sent=time.time() - 5)))
        time.sleep(0.5)
        for _ in range(10):
            good["seq"] += 1
            good["sent"] = time.time()
            s.put("ppc/obstacles", json.dumps(good))
            time.sleep(0.1)
        target = [json.loads(r.ok.payload.to_bytes()) for r in s.get("ppc/target", timeout=2.0) if r.ok]
    print(json.dumps({"states": states[-1:], "moving": any(st["status"] == "moving" for st in states),
                      "target": target}))
    """
)


def test_plain_client_against_the_document(ports, procs) -> None:
    pm, pt = ports(2)
    motion = procs.start(*motion_argv(pm, pt))
    client = subprocess.run(
        [sys.executable, "-c", CLIENT, f"tcp/127.0.0.1:{pm}"], capture_output=True, text=True, timeout=120
    )
    assert client.returncode == 0, client.stderr
    out = json.loads(client.stdout)
    assert out["moving"], out
    last = out["states"][0]
    assert last["rejected_by_reason"] == {"type": 3, "value": 4, "nonfinite": 2}, last["last_rejection"]
    assert last["inputs"]["obstacle_sets_stale"] == 1
    assert last["obstacles"] == ["table"] and last["status"] in ("moving", "reached")
    loop = last["loop"]
    assert loop["rate_hz"] == 1000 and 0.9 < loop["period_ms"] < 1.2 and loop["cycles"] > 1000
    assert out["target"] and out["target"][0]["position"] == [0.45, -0.35, 0.2]
    code, _, err = procs.stop(motion)
    assert code == 0, err
