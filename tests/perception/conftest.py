"""Shared fixtures: small synthetic datasets rendered into temporary directories (once per run)."""

from __future__ import annotations

from pathlib import Path

import pytest

from perception.perceive import warm_up
from perception.synthetic import paper_scene, touching_scene, write_dataset

REPO = Path(__file__).resolve().parents[2]
UOIS = REPO / "data" / "datasets" / "uois-tabletop"


@pytest.fixture(scope="session", autouse=True)
def _compiled() -> None:
    warm_up()  # numba kernels: compiled once (cached on disk), not inside a timed test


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
