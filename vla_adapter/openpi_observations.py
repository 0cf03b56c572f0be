"""Robot observations in the layouts openpi's input transforms read, ready for the tactile keys to be merged in.

openpi's policies turn a flat request dict into the model's inputs with one data transform per robot
(``DroidInputs``, ``LiberoInputs``, ``AlohaInputs`` in ``src/openpi/policies/``); each indexes fixed keys and
fails with a KeyError on a missing one. These builders give every key those transforms read, in their shapes and
dtypes: images (H, W, 3) uint8 for DROID and LIBERO, (3, H, W) uint8 per camera for ALOHA; joint state [rad],
gripper position in [0, 1]; the prompt as text. The tactile keys (``openpi_adapter.TACTILE_KEYS``) are added by
the client, never here.
"""

from __future__ import annotations

import numpy as np

from vla_adapter.errors import VlaAdapterError

IMAGE_HW = (224, 224)  # the resolution openpi's examples send (the server resizes anything else)


def _image(hw: tuple[int, int], channels_first: bool = False) -> np.ndarray:
    h, w = hw
    return np.zeros((3, h, w) if channels_first else (h, w, 3), np.uint8)


def droid_observation(prompt: str, joint_position_rad=None, gripper_position: float = 0.0,
                      image_hw: tuple[int, int] = IMAGE_HW) -> dict:
    """DROID: exterior and wrist images (H, W, 3) uint8, joint_position (7,) [rad], gripper_position (1,) in
    [0, 1], prompt."""
    joints = np.zeros(7) if joint_position_rad is None else np.asarray(joint_position_rad, np.float64)
    if joints.shape != (7,):
        raise VlaAdapterError(f"DROID joint_position: shape {joints.shape}, expected (7,) [rad]")
    return {
        "observation/exterior_image_1_left": _image(image_hw),
        "observation/wrist_image_left": _image(image_hw),
        "observation/joint_position": joints,
        "observation/gripper_position": np.array([gripper_position], np.float64),
        "prompt": prompt,
    }


def libero_observation(prompt: str, state=None, image_hw: tuple[int, int] = IMAGE_HW) -> dict:
    """LIBERO: third-person and wrist images (H, W, 3) uint8, state (8,), prompt."""
    state = np.zeros(8) if state is None else np.asarray(state, np.float64)
    if state.shape != (8,):
        raise VlaAdapterError(f"LIBERO state: shape {state.shape}, expected (8,)")
    return {"observation/state": state, "observation/image": _image(image_hw),
            "observation/wrist_image": _image(image_hw), "prompt": prompt}


def aloha_observation(prompt: str, state=None, image_hw: tuple[int, int] = IMAGE_HW) -> dict:
    """ALOHA: state (14,) (two arms of 6 joints [rad] + gripper), images of the four cameras (3, H, W) uint8,
    prompt."""
    state = np.zeros(14) if state is None else np.asarray(state, np.float64)
    if state.shape != (14,):
        raise VlaAdapterError(f"ALOHA state: shape {state.shape}, expected (14,)")
    cams = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")
    return {"state": state, "images": {c: _image(image_hw, channels_first=True) for c in cams}, "prompt": prompt}


OBSERVATIONS = {"droid": droid_observation, "libero": libero_observation, "aloha": aloha_observation}
