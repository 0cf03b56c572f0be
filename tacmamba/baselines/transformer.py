"""Causal Transformer baselines: re-encode the window every tick (as in the paper's table), or a KV cache.

Both use the same weights. `step` of the re-encoding variant runs the full causal encoder over the
history window each tick (O(L^2) attention per tick, what the paper measures); `KVCacheTransformer`
keeps each layer's keys and values and attends once per tick (O(L) per tick, the fair fast version).
Written with explicit q/k/v so the cache is visible; attention itself is torch's
scaled_dot_product_attention.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .front_end import ChannelFrontEnd


def sinusoidal_position(positions: torch.Tensor, d_model: int) -> torch.Tensor:
    """Vaswani et al. 2017 absolute encoding; positions (L,) -> (L, d_model)."""
    half = d_model // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / max(half, 1))
    ang = positions.float().unsqueeze(-1) * freq
    pe = torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)
    return F.pad(pe, (0, d_model - pe.shape[-1]))


class CausalSelfAttentionLayer(nn.Module):
    """Pre-norm causal multi-head self-attention + GELU feed-forward, (b, L, d) -> (b, L, d)."""

    def __init__(self, d_model: int, n_heads: int, d_ff: int):
        super().__init__()
        self.n_heads = n_heads
        self.norm1 = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.ff = nn.Sequential(nn.Linear(d_model, d_ff), nn.GELU(), nn.Linear(d_ff, d_model))

    def _heads(self, t):                      # (b, L, d) -> (b, heads, L, d/heads)
        b, length, d = t.shape
        return t.view(b, length, self.n_heads, d // self.n_heads).transpose(1, 2)

    def forward(self, h, cache=None):
        """h: (b, L, d). With cache (k, v) of past positions, h holds only new positions. Returns (h, (k, v))."""
        q, k, v = self.qkv(self.norm1(h)).chunk(3, dim=-1)
        q, k, v = self._heads(q), self._heads(k), self._heads(v)
        if cache is not None:
            k = torch.cat([cache[0], k], dim=2)
            v = torch.cat([cache[1], v], dim=2)
        causal = cache is None and h.shape[1] > 1
        a = F.scaled_dot_product_attention(q, k, v, is_causal=causal)
        b, _, length, _ = a.shape
        h = h + self.proj(a.transpose(1, 2).reshape(b, length, -1))
        return h + self.ff(self.norm2(h)), (k, v)


class TransformerBaseline(nn.Module):
    """A causal Transformer over the embedded force: (B, L, C) [N] -> (B, L, C * d_model)."""

    name = "transformer"

    def __init__(self, n_channels: int = 1, d_model: int = 16, n_heads: int = 2, n_layers: int = 2, d_ff: int = 64):
        super().__init__()
        self.front = ChannelFrontEnd(n_channels, d_model)
        self.layers = nn.ModuleList([CausalSelfAttentionLayer(d_model, n_heads, d_ff) for _ in range(n_layers)])
        self.norm_f = nn.LayerNorm(d_model)
        self.d_model = d_model
        self.feature_dim = n_channels * d_model

    def _encode(self, h):
        h = h + sinusoidal_position(torch.arange(h.shape[1]), self.d_model)
        for layer in self.layers:
            h, _ = layer(h)
        return self.norm_f(h)

    def forward(self, x):
        """Causal features (batch, L, F): tick t attends to ticks <= t."""
        return self.front.unfold(self._encode(self.front(x)), x.shape[0])

    def history_feature(self, x):
        """Feature (B, C * d_model) at the last tick of x (B, L, C) [N]."""
        return self.forward(x)[:, -1]

    def init_state(self, batch: int):
        """(RevIN state, empty history (B * C, 0, d_model) of embedded ticks)."""
        return (self.front.init_state(batch), torch.zeros(batch * self.front.n_channels, 0, self.d_model))

    def step(self, x_t, state):
        """Append the tick to the window and re-encode all of it: O(L^2) per tick."""
        revin_state, history = state
        h, revin_state = self.front.step(x_t, revin_state)
        history = torch.cat([history, h.unsqueeze(1)], dim=1)
        feat = self._encode(history)[:, -1]
        return self.front.unfold(feat, x_t.shape[0]), (revin_state, history)


class KVCacheTransformer(TransformerBaseline):
    """Same network; the step keeps every layer's keys/values and attends once per tick (O(L) per tick)."""

    name = "transformer_kv"

    def init_state(self, batch: int):
        """(RevIN state, position 0, no cached keys/values yet)."""
        return (self.front.init_state(batch), 0, tuple(None for _ in self.layers))

    def step(self, x_t, state):
        """One tick: x_t (B, C) [N] -> feature (B, C * d_model); appends this tick's keys/values."""
        revin_state, position, caches = state
        h, revin_state = self.front.step(x_t, revin_state)
        h = (h + sinusoidal_position(torch.tensor([position]), self.d_model)).unsqueeze(1)
        new_caches = []
        for layer, cache in zip(self.layers, caches):
            if cache is None:
                bc, heads = h.shape[0], layer.n_heads
                empty = h.new_zeros(bc, heads, 0, self.d_model // heads)
                cache = (empty, empty)
            h, cache = layer(h, cache)
            new_caches.append(cache)
        feat = self.norm_f(h[:, 0])
        return self.front.unfold(feat, x_t.shape[0]), (revin_state, position + 1, tuple(new_caches))
