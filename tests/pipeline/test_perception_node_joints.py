"""Joint positions matched to a frame's stamp (pipeline.nodes.joint_track): interpolation between
the samples around the stamp, the maximum age, the driver preferred to the motion node, samples
out of order, malformed ones counted."""

from __future__ import annotations

import numpy as np

from pipeline.nodes.joint_track import JointTrack
from pipeline.protocol import JointState, State


def test_interpolated_between_samples_within_the_age() -> None:
    track = JointTrack(2, max_age=0.1)
    track.add("state", 100.0, np.array([0.0, 1.0]))
    track.add("state", 100.1, np.array([1.0, 1.0]))
    q, source = track.at(100.025)
    assert source == "state" and np.allclose(q, [0.25, 1.0])
    assert np.allclose(track.at(100.15)[0], [1.0, 1.0])  # after the last sample, within the age
    assert track.at(100.25) is None and track.at(99.8) is None  # too far from any sample


def test_a_gap_longer_than_the_age_gives_the_nearest_sample_or_none() -> None:
    track = JointTrack(1, max_age=0.1)
    track.add("state", 10.0, np.array([0.0]))
    track.add("state", 11.0, np.array([1.0]))
    assert np.allclose(track.at(10.05)[0], [0.0])  # no interpolation across a 1 s gap
    assert track.at(10.5) is None


def test_the_driver_is_preferred_and_out_of_order_samples_are_sorted() -> None:
    track = JointTrack(1, max_age=0.1)
    track.add("state", 5.0, np.array([9.0]))
    track.add("joint_state", 5.02, np.array([2.0]))
    track.add("joint_state", 4.98, np.array([1.0]))  # arrives late
    q, source = track.at(5.0)
    assert source == "joint_state" and np.allclose(q, [1.5])
    only_state = JointTrack(1, max_age=0.1, sources=("state",))
    only_state.add("state", 5.0, np.array([9.0]))
    assert only_state.at(5.0)[1] == "state"


def test_messages_decoded_and_malformed_ones_counted() -> None:
    track = JointTrack(7, max_age=0.1)
    q = np.linspace(-0.3, 0.3, 7)
    track.subscriber("joint_state")(JointState(q, stamp=50.0).to_bytes(), "ppc/joint_state")
    z = np.zeros(3)
    track.subscriber("state")(State(1.0, "moving", q + 1, z, z, stamp=60.0).to_bytes(), "ppc/state")
    track.subscriber("state")(b"{not json", "ppc/state")
    track.subscriber("joint_state")(JointState(q[:3], stamp=50.0).to_bytes(), "ppc/joint_state")  # 3 joints
    assert track.rejected == 2
    assert np.allclose(track.at(50.0)[0], q) and np.allclose(track.at(60.0)[0], q + 1)
