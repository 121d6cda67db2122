"""A picture a person can check: the fitted obstacles drawn over the colour image."""

from __future__ import annotations

import colorsys

import numpy as np
from numpy.typing import NDArray

from perception.frames import RGBDFrame
from perception.geometry import invert


def _color(object_id: int) -> tuple[int, int, int]:
    # golden-ratio hues: the same object keeps its colour across frames (as the Rerun recording)
    r, g, b = colorsys.hsv_to_rgb((object_id * 0.618033988749895) % 1.0, 0.65, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def draw_overlay(frame: RGBDFrame, result: object, alpha: float = 0.35) -> NDArray[np.uint8]:
    """RGB image (H, W, 3): each object obstacle's silhouette filled translucently in its object's
    colour with its id, the table slab's visible outline in white, and a one-line summary."""
    import cv2

    h, w = frame.depth.shape
    base = (
        frame.color.copy()
        if frame.color is not None
        else cv2.applyColorMap(
            np.clip(np.nan_to_num(frame.depth) / 3.0 * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_BONE
        )
    )
    intr = frame.intrinsics
    T_cb = invert(result.T_base_camera)  # type: ignore[attr-defined]
    fill = base.copy()
    labels = []
    for obs in result.obstacles:  # type: ignore[attr-defined]
        V, _ = obs.shape.surface_mesh(16)
        pc = V @ T_cb[:3, :3].T + T_cb[:3, 3]
        front = pc[:, 2] > 0.05
        if front.sum() < 3:
            continue
        pc = pc[front]
        uv = np.stack([intr.fx * pc[:, 0] / pc[:, 2] + intr.cx, intr.fy * pc[:, 1] / pc[:, 2] + intr.cy], -1)
        uv = np.clip(uv, -4 * w, 5 * w).astype(np.float32)
        hull = cv2.convexHull(uv).astype(np.int32)
        if obs.label == "table":
            cv2.polylines(base, [hull], True, (255, 255, 255), 1, cv2.LINE_AA)
            continue
        color = _color(obs.object_id or 0)
        cv2.fillPoly(fill, [hull], color)
        cv2.polylines(base, [hull], True, color, 2, cv2.LINE_AA)
        top = hull[:, 0, :][np.argmin(hull[:, 0, 1])]
        labels.append((obs.id, (int(top[0]), int(max(12, top[1] - 4))), color))
    out = cv2.addWeighted(fill, alpha, base, 1 - alpha, 0)
    for text, at, color in labels:
        cv2.putText(out, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
    n_obj = len(result.object_ids)  # type: ignore[attr-defined]
    summary = f"{frame.name}: table + {n_obj} objects, {len(result.objects)} superellipsoids, {result.timings['total']:.1f} ms"  # type: ignore[attr-defined]
    cv2.putText(out, summary, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, summary, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return np.asarray(out, dtype=np.uint8)
