"""Compiled forward kinematics of a serial chain of revolute joints: joint frames, capsule end
points, point Jacobians and the tool Jacobian, in one call per control cycle.

The chain is the Pinocchio model read once at load (``parents``, joint ``placements`` (4x4), joint
``axes`` in their own frames), so nothing here repeats the URDF. With ``T_j`` the world pose of
joint j, its axis ``z_j = R_j a_j`` and origin ``o_j``, a point x rigidly attached to joint c moves at

    x' = sum_{i in chain(c)} (z_i x (x - o_i)) q_i'

(revolute joints), so column i of the point's Jacobian is ``z_i x (x - o_i)`` for the joints i on the
path from the base to c, zero otherwise; the tool's angular rows are ``z_i``. Reading the same
quantities back out of ``pin.Data`` from Python costs ~15 us a cycle; this ~1-2 us.
tests/motion/test_robot.py and test_arm_robots.py check it against Pinocchio.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def joint_frames(parents, placements, axes, q, work):  # pragma: no cover - numba
    """work[j] <- world pose (4x4) of joint j: oMi[j] = oMi[parent] M_j Rot(axis_j, q_j), joints in
    Pinocchio's order (parents before children, joint j uses q[j - 1])."""
    work[0] = np.eye(4)
    for j in range(1, parents.shape[0]):
        ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
        c, s = math.cos(q[j - 1]), math.sin(q[j - 1])
        v = 1.0 - c
        rot = np.empty((3, 3))  # Rodrigues
        rot[0, 0], rot[0, 1], rot[0, 2] = c + ax * ax * v, ax * ay * v - az * s, ax * az * v + ay * s
        rot[1, 0], rot[1, 1], rot[1, 2] = ay * ax * v + az * s, c + ay * ay * v, ay * az * v - ax * s
        rot[2, 0], rot[2, 1], rot[2, 2] = az * ax * v - ay * s, az * ay * v + ax * s, c + az * az * v
        m = work[parents[j]] @ placements[j]
        for r in range(3):
            for k in range(3):
                work[j, r, k] = m[r, 0] * rot[0, k] + m[r, 1] * rot[1, k] + m[r, 2] * rot[2, k]
            work[j, r, 3] = m[r, 3]
        work[j, 3, 0], work[j, 3, 1], work[j, 3, 2], work[j, 3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True)
def capsule_ends(work, cap_joints, cap_local, out):  # pragma: no cover - numba
    """out (L, 2, 3) <- world end points of the capsules from the joint poses ``work``."""
    for i in range(cap_joints.shape[0]):
        t = work[cap_joints[i]]
        for e in range(2):
            for r in range(3):
                out[i, e, r] = (
                    t[r, 0] * cap_local[i, e, 0]
                    + t[r, 1] * cap_local[i, e, 1]
                    + t[r, 2] * cap_local[i, e, 2]
                    + t[r, 3]
                )


@numba.njit(cache=True)
def capsule_points(parents, placements, axes, q, cap_joints, cap_local, work, out):  # pragma: no cover
    """World end points (L, 2, 3) of the capsules at q."""
    joint_frames(parents, placements, axes, q, work)
    capsule_ends(work, cap_joints, cap_local, out)


@numba.njit(cache=True)
def capsule_points_many(parents, placements, axes, qs, cap_joints, cap_local, work, out):  # pragma: no cover
    for i in range(qs.shape[0]):
        capsule_points(parents, placements, axes, qs[i], cap_joints, cap_local, work, out[i])


@numba.njit(cache=True)
def world_axes(work, axes, zaxes):  # pragma: no cover - numba
    """zaxes (nj, 3) <- every joint's rotation axis in the world frame (row 0 unused)."""
    for j in range(1, work.shape[0]):
        for r in range(3):
            zaxes[j, r] = work[j, r, 0] * axes[j, 0] + work[j, r, 1] * axes[j, 1] + work[j, r, 2] * axes[j, 2]


@numba.njit(cache=True)
def point_jacobian(x, joint, ancestors, work, zaxes, out):  # pragma: no cover - numba
    """out (3, n) <- Jacobian of world point x (3,) rigidly attached to ``joint``; ``ancestors``
    (nj, nj) bool: ancestors[c, i] when joint i moves joint c (i == c included)."""
    for i in range(1, work.shape[0]):
        col = i - 1
        if ancestors[joint, i]:
            dx = x[0] - work[i, 0, 3]
            dy = x[1] - work[i, 1, 3]
            dz = x[2] - work[i, 2, 3]
            z = zaxes[i]
            out[0, col] = z[1] * dz - z[2] * dy
            out[1, col] = z[2] * dx - z[0] * dz
            out[2, col] = z[0] * dy - z[1] * dx
        else:
            out[0, col] = 0.0
            out[1, col] = 0.0
            out[2, col] = 0.0


@numba.njit(cache=True)
def tool_kinematics(work, zaxes, ancestors, tool_joint, tool_local, pose, jac):  # pragma: no cover - numba
    """pose (4, 4) <- world pose of the tool frame (``tool_local`` in joint ``tool_joint``'s frame);
    jac (6, n) <- its Jacobian (linear rows: the tool point; angular rows: base-frame axes, as
    Pinocchio's LOCAL_WORLD_ALIGNED)."""
    t = work[tool_joint]
    for r in range(4):
        for c in range(4):
            pose[r, c] = (
                t[r, 0] * tool_local[0, c]
                + t[r, 1] * tool_local[1, c]
                + t[r, 2] * tool_local[2, c]
                + (t[r, 3] * tool_local[3, c])
            )
    lin = jac[:3]
    point_jacobian(pose[:3, 3], tool_joint, ancestors, work, zaxes, lin)
    for i in range(1, work.shape[0]):
        on = 1.0 if ancestors[tool_joint, i] else 0.0
        for r in range(3):
            jac[3 + r, i - 1] = on * zaxes[i, r]
