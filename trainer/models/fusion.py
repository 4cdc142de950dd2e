"""Fusion of the visual and audio embeddings v_t, a_t (each 512) into the GRU's input.

``concat``: SoundSpaces AV-Nav: [v, a] (1024).
``crfn``: CRFN, Algorithm 1: h = (U_v(v) + U_a(a)) / 2 in a shared space (U = Linear + ReLU;
the paper does not give their shape), then the fusion controller
v^ = tanh(LayerNorm(v) + beta_v h), a^ = tanh(LayerNorm(a) + beta_a h) with learnable scalars
beta_v, beta_a starting at ``beta_init``; output [v^, a^] (the paper does not say how v^ and a^
reach the GRU; we concatenate them as SoundSpaces concatenates v and a).
``crfn-nofc``: the "w/o fusion controller" ablation read literally: no LayerNorm, no learnable
beta, no tanh: v^ = v + h, a^ = a + h.
``crfn-fixed``: a control the paper does not run: CRFN with beta_v, beta_a frozen at
``beta_init`` (buffers, not parameters): in every run of the first study beta moved less than
0.02 from 0.2, so is a CRFN result the controller's learning, or the interaction alone?
``concat-matched``: a control the paper does not run: concat with CRFN's parameters, the same
Linear + ReLU layers where CRFN has its interaction layers, each kept to its own modality:
[v + U_v(v), a + U_a(a)] (CRFN has 2,050 more: its LayerNorms and betas, 0.04 % of the policy).
Is a CRFN gain its cross-modal residual, or ~12 % more parameters?
``concat-ln``: a control the paper does not run: LayerNorm on each modality, then [v, a]; CRFN's
normalisation without its interaction or beta, to ask whether a CRFN gain is just normalisation.
``attention``: self-attention over the two modality tokens in the style of FSAAVN (multi-head
attention with a residual connection and LayerNorm), output the two attended tokens (1024).
"""

from __future__ import annotations

import importlib

import torch
from torch import nn

from ..fusions import fusion_spec


class ConcatFusion(nn.Module):
    def __init__(self, size: int = 512):
        super().__init__()
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([v, a], dim=-1)


class ConcatLNFusion(nn.Module):
    def __init__(self, size: int = 512):
        super().__init__()
        self.norm_v = nn.LayerNorm(size)
        self.norm_a = nn.LayerNorm(size)
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.norm_v(v), self.norm_a(a)], dim=-1)


class Interaction(nn.Module):
    """h_interact = (U_v(v) + U_a(a)) / 2."""

    def __init__(self, size: int = 512, layers: int = 1):
        super().__init__()

        def mlp() -> nn.Sequential:
            return nn.Sequential(
                *[m for _ in range(layers) for m in (nn.Linear(size, size), nn.ReLU())]
            )

        self.u_v, self.u_a = mlp(), mlp()

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return 0.5 * (self.u_v(v) + self.u_a(a))


class CRFNFusion(nn.Module):
    def __init__(self, size: int = 512, beta_init: float = 0.2, interaction_layers: int = 1):
        super().__init__()
        self.interaction = Interaction(size, interaction_layers)
        self.norm_v = nn.LayerNorm(size)
        self.norm_a = nn.LayerNorm(size)
        self.beta_v = nn.Parameter(torch.tensor(float(beta_init)))
        self.beta_a = nn.Parameter(torch.tensor(float(beta_init)))
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        h = self.interaction(v, a)
        v_hat = torch.tanh(self.norm_v(v) + self.beta_v * h)
        a_hat = torch.tanh(self.norm_a(a) + self.beta_a * h)
        return torch.cat([v_hat, a_hat], dim=-1)


class CRFNFixedFusion(CRFNFusion):
    """CRFN whose betas stay at ``beta_init``: kept with the module (saved, moved to its device)
    but never trained."""

    def __init__(self, size: int = 512, beta_init: float = 0.2, interaction_layers: int = 1):
        super().__init__(size, beta_init, interaction_layers)
        del self.beta_v, self.beta_a
        self.register_buffer("beta_v", torch.tensor(float(beta_init)))
        self.register_buffer("beta_a", torch.tensor(float(beta_init)))


class ConcatMatchedFusion(nn.Module):
    def __init__(self, size: int = 512, interaction_layers: int = 1):
        super().__init__()
        # The interaction's own layers (u_v, u_a), neither seeing the other modality.
        self.own = Interaction(size, interaction_layers)
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([v + self.own.u_v(v), a + self.own.u_a(a)], dim=-1)


class CRFNNoFCFusion(nn.Module):
    def __init__(self, size: int = 512, interaction_layers: int = 1):
        super().__init__()
        self.interaction = Interaction(size, interaction_layers)
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        h = self.interaction(v, a)
        return torch.cat([v + h, a + h], dim=-1)


class AttentionFusion(nn.Module):
    def __init__(self, size: int = 512, heads: int = 4):
        super().__init__()
        self.attention = nn.MultiheadAttention(size, heads, batch_first=True)
        self.norm = nn.LayerNorm(size)
        self.output_size = 2 * size

    def forward(self, v: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        tokens = torch.stack([v, a], dim=1)  # (B, 2, 512)
        attended, _ = self.attention(tokens, tokens, tokens, need_weights=False)
        return self.norm(tokens + attended).flatten(1)


def make_fusion(kind: str, size: int = 512, **config) -> nn.Module:
    """The fusion ``kind`` of trainer/fusions.py, given the config fields it takes by name."""
    spec = fusion_spec(kind)
    module, _, cls = spec.module.partition(":")
    params = {p: config[p] for p in spec.params if p in config}  # else the module's defaults
    return getattr(importlib.import_module(module), cls)(size, **params)
