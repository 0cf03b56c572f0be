"""TactilePolicyClient: an openpi BasePolicy with the tactile keys merged, bounded retries, a metadata check."""

import socket

import numpy as np
import pytest
import torch
from openpi_client.action_chunk_broker import ActionChunkBroker
from openpi_client.base_policy import BasePolicy

from tacwire import StateFrame
from vla_adapter.mailbox import MailboxConfig, StateMailbox
from vla_adapter.openpi_adapter import TACTILE_KEYS, TACTILE_TOKEN_KEY
from vla_adapter.policy_server_standin import PolicyServerStandIn, TactileEchoPolicy
from vla_adapter.projector import ProjectorConfig, TactileProjector
from vla_adapter.tactile_policy import PolicyServerError, TactileMetadataWarning, TactilePolicyClient

D, W = 8, 32


def _projector():
    torch.manual_seed(0)
    return TactileProjector(ProjectorConfig(state_dim=D, embed_width=W, hidden_dim=16)).eval()


def _mailbox():
    mb = StateMailbox(MailboxConfig(staleness_limit_s=100.0))
    mb.publish(StateFrame.from_float(7, 0, 1, np.linspace(0, 1, D)))
    return mb


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_under_action_chunk_broker_with_tactile_keys_and_api_key():
    policy = TactileEchoPolicy(action_horizon=3, action_dim=2, state_dim=D, token_width=W)
    with PolicyServerStandIn(policy) as server, \
            TactilePolicyClient("127.0.0.1", server.port, _mailbox(), _projector(), D, api_key="s3cret") as client:
        assert isinstance(client, BasePolicy)
        broker = ActionChunkBroker(client, action_horizon=3)
        steps = [broker.infer({"prompt": "press"}) for _ in range(7)]
        broker.reset()
    assert [s["actions"].shape for s in steps] == [(2,)] * 7
    assert all(s["tactile_mask"].tolist() == [True] and s["tactile_seq"] == 7 for s in steps)
    assert len(policy.seen) == 3 and all(k in policy.seen[0] for k in TACTILE_KEYS)
    assert policy.seen[0][TACTILE_TOKEN_KEY].shape == (1, W)
    assert server.request_headers[0]["Authorization"] == "Api-Key s3cret"
    assert client.last_tactile is None  # reset() forgets the last read


def test_no_server_is_a_named_error_after_bounded_retries():
    port = _free_port()
    with pytest.raises(PolicyServerError, match=rf"no policy server at ws://127.0.0.1:{port}: 3 connection"):
        TactilePolicyClient("127.0.0.1", port, _mailbox(), _projector(), D, connect_attempts=3,
                            retry_interval_s=0.01)


def test_server_without_tactile_input_is_refused_or_warned():
    with PolicyServerStandIn(TactileEchoPolicy()) as server:  # declares no tactile input, like stock openpi
        with pytest.raises(PolicyServerError, match="no 'tactile' entry"):
            TactilePolicyClient("127.0.0.1", server.port, _mailbox(), _projector(), D)
        with pytest.warns(TactileMetadataWarning, match="ignores them"):
            client = TactilePolicyClient("127.0.0.1", server.port, _mailbox(), _projector(), D,
                                         require_tactile=False)
        with client:
            assert len(client.metadata_warnings) == 1
            assert client.infer({"prompt": "x"})["actions"].shape == (10, 8)


def test_wrong_token_width_is_named():
    with PolicyServerStandIn(TactileEchoPolicy(state_dim=D, token_width=2048)) as server:
        with pytest.raises(PolicyServerError, match="token_width is 2048, this client sends 32"):
            TactilePolicyClient("127.0.0.1", server.port, _mailbox(), _projector(), D)


def test_server_failure_carries_its_traceback():
    class Failing(TactileEchoPolicy):
        def infer(self, obs):
            raise KeyError("observation/wrist_image_left")

    with PolicyServerStandIn(Failing(state_dim=D, token_width=W)) as server, \
            TactilePolicyClient("127.0.0.1", server.port, _mailbox(), _projector(), D) as client:
        with pytest.raises(PolicyServerError, match="failed in infer: KeyError") as err:
            client.infer({"prompt": "x"})
        assert "Traceback" in err.value.server_traceback
        with pytest.raises(PolicyServerError, match="close code 1011"):
            client.infer({"prompt": "x"})
