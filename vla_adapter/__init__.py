"""Host side of the TacMamba fingertip: serial link, latest-state mailbox, soft-prompt projector,
openpi and LeRobot adapters, the 1 Hz consumer loop, and the frozen encoder's features of simulated
demonstrations (``demo_features``) that the LeRobot export and Stage 2 share.

Data flow: device (tacwire frames over a serial port) -> ``serial_link.SerialLink`` ->
``mailbox.StateMailbox`` -> ``projector.TactileProjector`` -> ``openpi_adapter`` / ``lerobot_export``.
Stage 2 (``stage2``) sits above this package; nothing here imports it.
"""

import importlib

# Imported on first use, so that `python -m vla_adapter <command>` loads torch, pyserial or openpi-client only
# for the commands that need them (a usage error or a bad input file is answered in well under a second).
_EXPORTS = {
    "MailboxConfig": "vla_adapter.mailbox", "MailboxRead": "vla_adapter.mailbox", "StateMailbox": "vla_adapter.mailbox",
    "FrozenEncoderProjector": "vla_adapter.projector", "ProjectorConfig": "vla_adapter.projector",
    "TactileProjector": "vla_adapter.projector",
    "LinkConfig": "vla_adapter.serial_link", "SerialLink": "vla_adapter.serial_link",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'vla_adapter' has no attribute {name!r}")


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
