"""The firmware's numpy reference kernel lives in `integer_step` (below the export stage and the firmware):
`integer_step.ReferenceStep` (one row at a time, no float) and its sizes. Re-exported here for firmware code."""

from integer_step.image_layout import flash_weight_bytes, ram_state_bytes, weight_sections
from integer_step.kernel import Stream
from integer_step.reference import ReferenceStep

__all__ = ["ReferenceStep", "Stream", "flash_weight_bytes", "ram_state_bytes", "weight_sections"]
