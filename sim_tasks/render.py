"""A small RGB camera frame per policy step, drawn from what the camera feature says (so it shows exactly what
a vision-only policy sees: the layout, the arm, the occlusion; never the click count or the box's content).

Frames are (N, 32, 32, 3) uint8. Button: the three buttons in their colours on the panel, the arm above its
slot, lowered while pressing (then it covers the button). Fries: the plate, the opaque box, the arm with the
gripper open or closed. Cloth: the garment losing one side per fold, the basket, the fingertip short of the
edge as the camera sees it (through the wrinkle noise).
"""

from __future__ import annotations

import numpy as np

from sim_tasks.errors import SimTaskError

FRAME_HW = (32, 32)
_BG = (200, 200, 200)
_ARM = (40, 40, 40)
_COLOURS = ((40, 90, 220), (235, 120, 180), (130, 60, 170))  # blue, pink, purple: the press order


def _arm(img: np.ndarray, x_px: int, bottom: int) -> None:
    img[:bottom, max(0, x_px - 2):x_px + 2] = _ARM


def _button_frame(v: np.ndarray) -> np.ndarray:
    img = np.empty((*FRAME_HW, 3), np.uint8)
    img[:] = _BG
    layout = v[:9].reshape(3, 3)                       # [colour, slot]
    for slot in range(3):
        cx = 6 + 10 * slot
        img[22:27, cx - 3:cx + 3] = _COLOURS[int(np.argmax(layout[:, slot]))]
    x_px = int(round(6 + 20 * float(np.clip(v[9], 0, 1))))
    bottom = 26 if v[10] > 0.5 else (12 if v[11] > 0.5 else 20)  # occluded: on the button; hovering: up
    _arm(img, x_px, bottom)
    return img


def _fries_frame(v: np.ndarray) -> np.ndarray:
    img = np.empty((*FRAME_HW, 3), np.uint8)
    img[:] = _BG
    img[25:28, 2:11] = (250, 250, 250)                  # plate
    img[16:29, 21:31] = (120, 80, 40)                   # opaque box
    x_px = int(round(6 + 20 * float(np.clip(v[0], 0, 1))))
    _arm(img, x_px, 18)
    gap = 0 if v[1] > 0.5 else 2                        # gripper closed / open
    img[18:22, max(0, x_px - 3 - gap):max(0, x_px - 1 - gap)] = _ARM
    img[18:22, x_px + 1 + gap:x_px + 3 + gap] = _ARM
    return img


def _cloth_frame(v: np.ndarray) -> np.ndarray:
    img = np.empty((*FRAME_HW, 3), np.uint8)
    img[:] = _BG
    folds = int(np.argmax(v[:5]))
    # the garment: a square that loses one side per fold (top, bottom, right, left), then the basket
    top, bottom, left, right = 8 + 3 * (folds > 0), 24 - 3 * (folds > 1), 6, 26 - 4 * (folds > 2)
    left += 4 * (folds > 3)
    if v[7] <= 0.5:
        img[top:bottom, left:right] = (90, 140, 200)
    img[26:31, 24:31] = (150, 110, 60)                 # basket
    x_px = int(round(np.clip(right - 2 * float(v[5]) * 4, 1, 30)))  # fingertip short of the (seen) edge
    _arm(img, x_px, 14)
    gap = 0 if v[6] > 0.5 else 2
    img[14:17, max(0, x_px - 3 - gap):max(0, x_px - 1 - gap)] = _ARM
    img[14:17, x_px + 1 + gap:x_px + 3 + gap] = _ARM
    return img


def render_frames(task_name: str, vis: np.ndarray) -> np.ndarray:
    """Camera features (N, V) of task `task_name` -> frames (N, 32, 32, 3) uint8."""
    draw = {"button": _button_frame, "fries": _fries_frame, "cloth": _cloth_frame}.get(task_name)
    if draw is None:
        raise SimTaskError(f"render: no camera for task {task_name!r}")
    vis = np.asarray(vis)
    if vis.ndim != 2:
        raise SimTaskError(f"render: camera features must be (N, V), got shape {vis.shape}")
    return np.stack([draw(v) for v in vis]) if len(vis) else np.zeros((0, *FRAME_HW, 3), np.uint8)
