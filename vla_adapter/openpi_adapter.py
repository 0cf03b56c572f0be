"""Put the tactile state and its soft-prompt token into an openpi observation dict.

Observation keys added (flat, "/"-separated like openpi's DROID/LIBERO examples, so they survive
``openpi_client.msgpack_numpy`` and openpi's ``transforms.flatten_dict`` unchanged):

- ``observation/tactile_state``: float32 (D,), the encoder state h_t (zeros when not valid)
- ``observation/tactile_token``: float32 (n_tokens, W), the projected soft prompt z_tac; W = 2048
  (Gemma-2B, the PaliGemma width of pi0/pi0.5)
- ``observation/tactile_mask``: bool (n_tokens,), False for a stale/invalid/reset state (token is zeros)
- ``observation/tactile_seq``: int64 scalar, frame sequence number (-1 when there is none)
- ``observation/tactile_age_s``: float32 scalar, host-side age of the state at read time [s]
- ``observation/tactile_generation``: int64 scalar, mailbox generation of the read

Where the token goes inside openpi (read from openpi ``src/openpi/models/pi0.py``): ``Pi0.embed_prefix``
builds the prefix as [image tokens of every camera (SigLIP, ``ar_mask`` False)] + [embedded
``tokenized_prompt`` (``ar_mask`` False)]. z_tac is a prefix token: append it right after the image
loop and before the language block, i.e. ``tokens.append(obs.tactile_token)`` (already at the
PaliGemma width, 2048 for gemma_2b), ``input_mask.append(obs.tactile_mask)`` and
``ar_mask += [False] * n_tokens``, so image, tactile and language tokens attend to each other
bidirectionally and the action expert (suffix) attends to it through the KV cache. ``positions`` is
``cumsum(input_mask) - 1`` in ``sample_actions``/``compute_loss``, so a masked (invalid) tactile token
consumes no position and no attention. This works the same for pi0 and pi0.5 (the suffix differs,
the prefix does not). Alternatively send only ``tactile_state`` and put the projector (trainable,
encoder frozen: Stage 2) inside the model, as an ``nnx.Linear`` applied in ``embed_prefix``.

Which openpi input transforms must pass the keys through (``policy_config.create_trained_policy``
composes repack -> InjectDefaultPrompt -> data transforms -> Normalize -> model transforms):

- ``RepackTransform`` (training from a LeRobot dataset) keeps only keys named in its structure:
  add e.g. ``"observation/tactile_state": "observation.tactile_state"``.
- The robot's data transform (``DroidInputs``, ``LiberoInputs``, ``AlohaInputs``...) builds a new
  dict with only state/image/image_mask/actions/prompt: it must copy ``tactile_state``,
  ``tactile_token`` and ``tactile_mask`` (renamed without the ``observation/`` prefix).
- ``Normalize``/``Unnormalize`` only touch keys present in ``norm_stats`` (non-strict): add
  ``tactile_state`` stats if you normalise it, nothing is needed for the token.
- ``ResizeImages``, ``TokenizePrompt``, ``PadStatesAndActions`` leave other keys alone.
- ``Observation.from_dict`` and ``preprocess_observation`` (``models/model.py``) rebuild the
  Observation from known fields only: add ``tactile_token``/``tactile_mask`` fields to
  ``Observation`` and carry them in both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from tacbase.errors import require_module
from vla_adapter.errors import VlaAdapterError
from vla_adapter.mailbox import MailboxRead, StateMailbox
from vla_adapter.projector import TactileProjector

websocket_client_policy = require_module("openpi_client.websocket_client_policy", "pip install 'openpi-client>=0.1'")

TACTILE_STATE_KEY = "observation/tactile_state"
TACTILE_TOKEN_KEY = "observation/tactile_token"
TACTILE_MASK_KEY = "observation/tactile_mask"
TACTILE_SEQ_KEY = "observation/tactile_seq"
TACTILE_AGE_KEY = "observation/tactile_age_s"
TACTILE_GENERATION_KEY = "observation/tactile_generation"
TACTILE_KEYS = (TACTILE_STATE_KEY, TACTILE_TOKEN_KEY, TACTILE_MASK_KEY, TACTILE_SEQ_KEY, TACTILE_AGE_KEY,
                TACTILE_GENERATION_KEY)

# A server that feeds the token into its model says so in the metadata it sends after the handshake; a stock
# openpi server sends none and silently drops the tactile keys, which a client can only learn from this entry.
TACTILE_METADATA_KEY = "tactile"
TACTILE_METADATA_VERSION = 1


def tactile_metadata(state_dim: int, token_width: int, n_tokens: int = 1) -> dict:
    """The server-metadata entry declaring tactile support: the keys read, h_t length D, token (n_tokens, W)."""
    return {"version": TACTILE_METADATA_VERSION, "keys": list(TACTILE_KEYS), "state_dim": int(state_dim),
            "token_width": int(token_width), "n_tokens": int(n_tokens)}


@dataclass(frozen=True)
class TactileObservation:
    """The tactile entries of one observation plus when the token became available."""

    entries: dict
    token_ready_time_s: float  # time.monotonic() when z_tac was computed
    read: MailboxRead
    project_s: float


def tactile_entries(
    read: MailboxRead, projector: TactileProjector | None, state_dim: int
) -> TactileObservation:
    """Build the tactile keys from one mailbox read. An invalid read gives zeros and mask False."""
    t0 = time.perf_counter()
    if read.valid:
        state = np.asarray(read.state, np.float32)
        if state.shape != (state_dim,):
            raise VlaAdapterError(f"tactile state has shape {state.shape}, projector expects ({state_dim},)")
    else:
        state = np.zeros(state_dim, np.float32)
    entries = {
        TACTILE_STATE_KEY: state,
        TACTILE_SEQ_KEY: np.int64(read.seq if (read.valid and read.seq is not None) else -1),
        TACTILE_AGE_KEY: np.float32(read.age_s if read.age_s is not None else np.inf),
        TACTILE_GENERATION_KEY: np.int64(read.mailbox_generation),
    }
    if projector is not None:
        with torch.no_grad():
            z, mask = projector(torch.tensor(state)[None], torch.tensor([read.valid]))
        entries[TACTILE_TOKEN_KEY] = z[0].numpy().astype(np.float32)
        entries[TACTILE_MASK_KEY] = mask[0].numpy()
    else:
        entries[TACTILE_MASK_KEY] = np.array([read.valid])
    project_s = time.perf_counter() - t0
    return TactileObservation(entries, time.monotonic(), read, project_s)


class TactileOpenpiClient:
    """openpi websocket client that adds the latest tactile state/token to every observation.

    ``infer(obs)`` reads the mailbox once, projects, merges the tactile keys into a copy of ``obs``
    and calls ``WebsocketClientPolicy.infer``. Returns (action dict, TactileObservation). This pair is not openpi's
    policy interface: ``vla_adapter.tactile_policy.TactilePolicyClient`` is the ``BasePolicy`` form (bounded
    retries, server-metadata check, api_key), the one to put under ``ActionChunkBroker``.
    """

    def __init__(self, host: str, port: int, mailbox: StateMailbox, projector: TactileProjector | None,
                 state_dim: int) -> None:
        self.policy = websocket_client_policy.WebsocketClientPolicy(host=host, port=port)
        self.mailbox = mailbox
        self.projector = projector
        self.state_dim = state_dim

    def infer(self, obs: dict) -> tuple[dict, TactileObservation]:
        tac = tactile_entries(self.mailbox.read(), self.projector, self.state_dim)
        merged = dict(obs)
        clash = set(merged) & set(tac.entries)
        if clash:
            raise VlaAdapterError(f"observation already has tactile keys {sorted(clash)}")
        merged.update(tac.entries)
        return self.policy.infer(merged), tac

    def server_metadata(self) -> dict:
        return self.policy.get_server_metadata()

    def close(self) -> None:
        # openpi_client 0.1.2 has no close(); the connection object is private but closing it
        # is the only way to end the session cleanly.
        ws = getattr(self.policy, "_ws", None)
        if ws is not None:
            ws.close()
