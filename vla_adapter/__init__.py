"""Host side of the TacMamba fingertip: serial link, latest-state mailbox, soft-prompt projector,
openpi and LeRobot adapters, the 1 Hz consumer loop, and the frozen encoder's features of simulated
demonstrations (``demo_features``) that the LeRobot export and Stage 2 share.

Data flow: device (tacwire frames over a serial port) -> ``serial_link.SerialLink`` ->
``mailbox.StateMailbox`` -> ``projector.TactileProjector`` -> ``openpi_adapter`` / ``lerobot_export``.
Stage 2 (``stage2``) sits above this package; nothing here imports it.
"""

from vla_adapter.mailbox import MailboxConfig, MailboxRead, StateMailbox
from vla_adapter.projector import FrozenEncoderProjector, ProjectorConfig, TactileProjector
from vla_adapter.serial_link import LinkConfig, SerialLink

__all__ = [
    "FrozenEncoderProjector",
    "LinkConfig",
    "MailboxConfig",
    "MailboxRead",
    "ProjectorConfig",
    "SerialLink",
    "StateMailbox",
    "TactileProjector",
]
