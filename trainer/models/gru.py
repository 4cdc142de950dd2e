"""A 1-layer GRU over a rollout with episode resets, fast on CPU: ``gru_sequence``.

The same function as ``torch.nn.GRU`` (gate order r, z, n; n = tanh(W_in x + b_in + r * (W_hn h
+ b_hn)); h' = (1 - z) n + z h) with the hidden state zeroed where ``masks`` is 0, on the
module's own parameters, so checkpoints are unchanged. Why not ``nn.GRU`` itself: its backward
on CPU runs one weight-gradient matmul per time step (a rank-N update of the 1536 x 512 W_hh
gradient, then an add), which at PPO's mini-batches of a few envs costs more than the rest of
the recurrence. Here the input projection is one matmul over all steps, the backward loop
carries only dh, and W_hh's gradient is one matmul over all steps (docs/BENCHMARKS.md,
"Recurrence and optimiser"). Resets need no splitting of the sequence.

The recurrence runs in fp32 even under bf16 autocast: its matmuls are a few rows each, where
bf16 saves nothing, and the rollout's single steps (``gru_step``) and the update's sequence then
compute the same numbers.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def _cell(gi: torch.Tensor, h: torch.Tensor, w_hh: torch.Tensor, b_hh: torch.Tensor):
    """One step from the input projection ``gi`` (N, 3H): (h', r, z, n, W_hn h + b_hn)."""
    gh = torch.addmm(b_hh, h, w_hh.t())
    i_r, i_z, i_n = gi.chunk(3, dim=1)
    h_r, h_z, h_n = gh.chunk(3, dim=1)
    r = torch.sigmoid(i_r + h_r)
    z = torch.sigmoid(i_z + h_z)
    n = torch.tanh(torch.addcmul(i_n, r, h_n))
    return n + z * (h - n), r, z, n, h_n


class _Recurrence(torch.autograd.Function):
    """h_t = cell(gi_t, h_{t-1} * m_t) for t < T: outputs (T, N, H) and h_T, with a backward
    that keeps only dh in its loop."""

    @staticmethod
    def forward(ctx, gi, h, masks, w_hh, b_hh):
        t_len, n, h3 = gi.shape
        size = h3 // 3
        saved = gi.new_empty(5, t_len, n, size)  # h_{t-1} * m_t, r, z, n, W_hn h + b_hn
        out = gi.new_empty(t_len, n, size)
        for t in range(t_len):
            h = h * masks[t]
            saved[0, t] = h
            h, saved[1, t], saved[2, t], saved[3, t], saved[4, t] = _cell(gi[t], h, w_hh, b_hh)
            out[t] = h
        ctx.save_for_backward(saved, masks, w_hh)
        return out, h

    @staticmethod
    def backward(ctx, d_out, d_last):
        saved, masks, w_hh = ctx.saved_tensors
        h_prev, r_all, z_all, n_all, hn_all = saved
        t_len, n, size = h_prev.shape
        d_gi = d_out.new_empty(t_len, n, 3 * size)
        d_gh = d_out.new_empty(t_len, n, 3 * size)
        dh = d_last  # autograd passes zeros for an unused output (materialised gradients)
        for t in range(t_len - 1, -1, -1):
            dh = dh + d_out[t]
            r, z, new = r_all[t], z_all[t], n_all[t]
            d_n = dh * (1 - z) * (1 - new * new)
            d_z = dh * (h_prev[t] - new) * z * (1 - z)
            d_r = d_n * hn_all[t] * r * (1 - r)
            d_gi[t, :, :size], d_gi[t, :, size : 2 * size], d_gi[t, :, 2 * size :] = d_r, d_z, d_n
            d_gh[t, :, : 2 * size] = d_gi[t, :, : 2 * size]
            d_gh[t, :, 2 * size :] = d_n * r
            dh = (dh * z + d_gh[t] @ w_hh) * masks[t]
        flat = d_gh.view(-1, 3 * size)
        return d_gi, dh, None, flat.t() @ h_prev.reshape(-1, size), flat.sum(dim=0)


def _fp32(device: torch.device):
    return torch.autocast(device_type=device.type, enabled=False)


def gru_sequence(
    gru: nn.GRU, x: torch.Tensor, h: torch.Tensor, masks: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """x (T, N, in), h (N, H) before step 0, masks (T, N, 1): outputs (T, N, H) and h_T."""
    gi = F.linear(x, gru.weight_ih_l0, gru.bias_ih_l0)  # one matmul for all steps (autocast)
    with _fp32(x.device):
        return _Recurrence.apply(
            gi.float(), h.float(), masks.float(), gru.weight_hh_l0, gru.bias_hh_l0
        )


def gru_step(gru: nn.GRU, x: torch.Tensor, h: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """One step for a batch: x (N, in), h (N, H), masks (N, 1) -> h' (N, H)."""
    gi = F.linear(x, gru.weight_ih_l0, gru.bias_ih_l0)
    with _fp32(x.device):
        return _cell(gi.float(), h.float() * masks, gru.weight_hh_l0, gru.bias_hh_l0)[0]
