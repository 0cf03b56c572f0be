"""Regression pin of the host stage: one float16 state frame's exact wire bytes, and what the host makes of it
(mailbox read -> seeded projector -> the openpi observation's tactile entries)."""

import numpy as np
import pytest
import torch

from tacwire import FrameDecoder, StateFrame, encode_frame
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_adapter import (
    TACTILE_MASK_KEY,
    TACTILE_SEQ_KEY,
    TACTILE_STATE_KEY,
    TACTILE_TOKEN_KEY,
    tactile_entries,
)
from vla_adapter.projector import ProjectorConfig, TactileProjector

WIRE_HEX = "03010201022901010487d61201010101020202040106bc55b55535063cad6f1b7e00"


def test_state_frame_through_mailbox_and_projector_is_pinned():
    frame = StateFrame.from_float(41, 1_234_567, 2, np.linspace(-1, 1, 4), dtype="float16")
    wire = encode_frame(frame)
    assert wire.hex() == WIRE_HEX and len(wire) == 34
    decoded = FrameDecoder(synced_at_start=True).feed(wire)
    assert len(decoded) == 1
    mailbox = StateMailbox(MailboxConfig(staleness_limit_s=1.0))
    mailbox.publish(decoded[0], host_rx_time_s=10.0)
    read = mailbox.read(now_s=10.001)
    assert read.valid and read.seq == 41 and read.device_time_us == 1_234_567 and read.encoder_generation == 2
    torch.manual_seed(0)
    projector = TactileProjector(ProjectorConfig(state_dim=4, embed_width=4, hidden_dim=8)).eval()
    entries = tactile_entries(read, projector, 4).entries
    assert entries[TACTILE_STATE_KEY].tolist() == [-1.0, -0.333251953125, 0.333251953125, 1.0]  # float16 steps
    np.testing.assert_allclose(entries[TACTILE_TOKEN_KEY],
                               [[0.20729366, 0.08690014, 0.36199930, 0.22556383]], rtol=1e-6, atol=1e-7)
    assert entries[TACTILE_MASK_KEY].tolist() == [True] and int(entries[TACTILE_SEQ_KEY]) == 41
    assert entries[TACTILE_TOKEN_KEY].dtype == np.float32


def test_stale_read_gives_zero_token_and_false_mask():
    mailbox = StateMailbox(MailboxConfig(staleness_limit_s=0.05))
    mailbox.publish(StateFrame.from_float(1, 0, 0, np.ones(4)), host_rx_time_s=10.0)
    projector = TactileProjector(ProjectorConfig(state_dim=4, embed_width=4, hidden_dim=8)).eval()
    entries = tactile_entries(mailbox.read(now_s=11.0), projector, 4).entries
    assert entries[TACTILE_MASK_KEY].tolist() == [False] and int(entries[TACTILE_SEQ_KEY]) == -1
    assert entries[TACTILE_TOKEN_KEY].tolist() == [[0.0] * 4]
    assert float(entries["observation/tactile_age_s"]) == pytest.approx(1.0)
