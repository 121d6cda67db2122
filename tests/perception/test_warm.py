"""After :func:`perception.warm.warm_up`, perceiving a real frame compiles no numba kernel: the
first frame of ``ppc perceive``, the bench or a node costs what the next ones cost."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from perception.perceive import Perceiver
from perception.warm import warm_frame

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data"
SETS = [REPO / "data" / "datasets" / "uois-tabletop"] + [
    SHARED / name for name in ("m2t2-robot-in-view", "gqcnn-bin", "gqcnn-clutter", "osd-clutter")
]


CHECK = """
import gc, sys
from numba.core.registry import CPUDispatcher
from perception.frames import open_dataset
from perception.perceive import Perceiver
from perception.warm import warm_up

def signatures():
    return {f"{d.py_func.__module__}.{d.py_func.__name__}": {str(s) for s in d.signatures}
            for d in gc.get_objects() if isinstance(d, CPUDispatcher)}

warm_up()
before = signatures()
for root in sys.argv[1:]:
    for frame in open_dataset(root):
        Perceiver().perceive(frame)
new = {k: sorted(v - before.get(k, set())) for k, v in signatures().items() if v - before.get(k, set())}
print(new)
sys.exit(1 if new else 0)
"""


def test_the_warm_up_scene_takes_a_real_frames_branches() -> None:
    for pose_known in (True, False):
        result = Perceiver().perceive(warm_frame(pose_known))
        assert result.table is not None and not result.warnings
        assert len(result.object_ids) >= 4 and result.noise  # objects, and boxed isolated specks
        assert result.coverage.coverage == 1.0


def test_no_kernel_is_compiled_after_the_warm_up() -> None:
    """In a fresh interpreter (this one's tests compiled kernels of their own), as a tool starts."""
    roots = [str(r) for r in SETS if r.is_dir()]
    assert roots[0].endswith("uois-tabletop")  # the bundled set at least; the shared ones when present
    done = subprocess.run([sys.executable, "-c", CHECK, *roots], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, (
        f"kernels compiled after warm_up on real frames: {done.stdout} {done.stderr[-2000:]}"
    )
