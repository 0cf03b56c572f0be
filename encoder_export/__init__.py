"""Export stage: the TacMamba step as ONNX (fp32; int16x8 integer graph, bit-exact with the firmware; a
float-QDQ variant), the integer step spec and its firmware image.

Data flows one way: tacmamba (encoder, data) -> encoder_export -> firmware_sim. Nothing here imports
firmware_sim. The arithmetic is specified in QUANTIZATION.md; `integer_kernel` is its numpy reference.
"""

from .errors import ExportError, ImageFormatError, ProfileError, QuantizationError
from .firmware_image import FirmwareImage, read_image, write_image

__all__ = ["ExportError", "FirmwareImage", "ImageFormatError", "ProfileError", "QuantizationError", "read_image",
           "write_image"]
