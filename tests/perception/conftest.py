"""Shared fixtures: small synthetic datasets rendered into temporary directories (once per run)."""

from __future__ import annotations

from pathlib import Path

import pytest

from perception.cloud import grid_depth, rays, valid_mask
from perception.frames import open_dataset
from perception.geometry import invert
from perception.synthetic import paper_scene, touching_scene, write_dataset
from perception.table import TableConfig, find_table
from perception.warm import warm_up
from perception.workspace import Workspace

REPO = Path(__file__).resolve().parents[2]
UOIS = REPO / "data" / "datasets" / "uois-tabletop"


@pytest.fixture(scope="session", autouse=True)
def _compiled() -> None:
    warm_up()  # numba kernels: compiled once (cached on disk), not inside a timed test


@pytest.fixture(scope="session")
def uois_classify_args() -> tuple[object, ...]:
    """:func:`perception.classify.classify`'s arguments for the first bundled uois frame (a real
    table: every class), grazing test included."""
    frame = open_dataset(UOIS).read(0)
    intr = frame.intrinsics
    z = grid_depth(frame.depth)
    valid = valid_mask(z, 0.15, 3.0)
    table = find_table(z, valid, intr, 1, None, TableConfig(), slab_band=0.012, slab_grow=0.03)
    fu, fv = rays(intr)
    grazing = (2.0 / intr.fx, 2.0 / intr.fy, 6.0)
    return (z, valid, fu, fv, invert(table.T_camera_table), Workspace.reach(), table, 0.012, 0.03, grazing)


@pytest.fixture(scope="session")
def paper_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper scene, two noisy frames, camera pose given."""
    return write_dataset(tmp_path_factory.mktemp("paper"), paper_scene(), frames=2, seed=1)


@pytest.fixture(scope="session")
def paper_nopose_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper scene, one frame, no camera pose (base frame found on the table)."""
    return write_dataset(
        tmp_path_factory.mktemp("paper_nopose"), paper_scene(), frames=1, seed=2, pose_given=False
    )


@pytest.fixture(scope="session")
def touching_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("touching"), touching_scene(), frames=1, seed=3)
