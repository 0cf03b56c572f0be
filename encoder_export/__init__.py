"""Export stage: the TacMamba step as ONNX (fp32; the int16x8 integer graph, bit-exact with the firmware; a
float-QDQ variant), the firmware image and its C header, and a parity report (`python -m encoder_export`).

Data flows one way: tacmamba (encoder) -> encoder_export -> firmware_sim, with the integer step's spec,
kernels and image format in `integer_step` below both. Nothing here imports firmware_sim.
"""

from .errors import ExportError, ProfileError

__all__ = ["ExportError", "ProfileError"]
