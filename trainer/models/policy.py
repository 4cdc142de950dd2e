"""The recurrent actor-critic: encoders -> fusion -> GRU(512) -> actor and critic heads.

As SoundSpaces' AudioNavBaselinePolicy: a 1-layer GRU whose hidden state is reset where an
episode starts (``masks`` = 0), a categorical actor Linear(512, 4) (orthogonal, gain 0.01) and a
critic Linear(512, 1) (orthogonal); GRU weights orthogonal, biases zero.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Categorical

from ..fusions import fusion_spec
from .encoders import OUTPUT_SIZE, AudioCNN, VisualCNN
from .fusion import make_fusion
from .gru import gru_sequence, gru_step

HIDDEN_SIZE = 512
NUM_ACTIONS = 4


def sample_inverse_cdf(probs: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """The action whose CDF interval holds u, per row: (N, A) probabilities, (N,) u -> (N,).

    The first index whose CDF exceeds u * total (``right=True``): an action of probability 0
    has an empty interval and is never drawn, even at u = 0 or where the CDF rounds below 1.
    """
    cdf = probs.cumsum(dim=-1)
    target = (uniforms.to(cdf.dtype) * cdf[..., -1]).unsqueeze(-1)
    index = torch.searchsorted(cdf, target, right=True).squeeze(-1)
    return index.clamp(max=probs.shape[-1] - 1)


class RecurrentEncoder(nn.Module):
    """A GRU that zeroes its state where ``masks`` is 0 (the first step of an episode)."""

    def __init__(self, input_size: int, hidden_size: int = HIDDEN_SIZE):
        super().__init__()
        self.gru = nn.GRU(input_size, hidden_size)
        for name, p in self.gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(p)
            else:
                nn.init.constant_(p, 0.0)

    def step(
        self, x: torch.Tensor, h: torch.Tensor, masks: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step for a batch: x (N, in), h (N, H), masks (N, 1); returns (out, h'), equal."""
        h = gru_step(self.gru, x, h, masks)
        return h, h

    def sequence(
        self, x: torch.Tensor, h: torch.Tensor, masks: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A rollout: x (T, N, in), h (N, H) at t = 0, masks (T, N, 1); returns (T, N, H), h_T."""
        return gru_sequence(self.gru, x, h, masks)


class AudioNavPolicy(nn.Module):
    """``observation_shapes``: the env's single observation space shapes by key;
    ``fusion_params``: the config fields the fusion takes (its row of trainer/fusions.py)."""

    def __init__(
        self,
        observation_shapes: dict[str, tuple[int, ...]],
        fusion: str = "concat",
        **fusion_params,
    ):
        super().__init__()
        depth, rgb = "depth" in observation_shapes, "rgb" in observation_shapes
        audio = "spectrogram" in observation_shapes
        if not (depth or rgb or audio):
            raise ValueError("the policy needs at least one of depth, rgb, spectrogram")
        self.visual_encoder = (
            VisualCNN(depth, rgb, observation_shapes.get("depth", observation_shapes.get("rgb"))[0])
            if (depth or rgb)
            else None
        )
        self.audio_encoder = AudioCNN(*observation_shapes["spectrogram"][:2]) if audio else None
        both = self.visual_encoder is not None and self.audio_encoder is not None
        # Only CRFN's fusion controller learns beta_v, beta_a (trainer/fusions.py says which).
        self.learns_betas = both and fusion_spec(fusion).learns_betas
        if both:
            self.fusion = make_fusion(fusion, OUTPUT_SIZE, **fusion_params)
            fused = self.fusion.output_size
        else:
            if fusion != "concat":
                raise ValueError(
                    f"fusion={fusion!r} needs both modalities; one-modality agents use 'concat'"
                )
            self.fusion = None
            fused = OUTPUT_SIZE
        self.rnn = RecurrentEncoder(fused)
        self.actor = nn.Linear(HIDDEN_SIZE, NUM_ACTIONS)
        nn.init.orthogonal_(self.actor.weight, gain=0.01)
        nn.init.constant_(self.actor.bias, 0.0)
        self.critic = nn.Linear(HIDDEN_SIZE, 1)
        nn.init.orthogonal_(self.critic.weight)
        nn.init.constant_(self.critic.bias, 0.0)

    def features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        v = self.visual_encoder(obs) if self.visual_encoder is not None else None
        a = self.audio_encoder(obs) if self.audio_encoder is not None else None
        if self.fusion is not None:
            return self.fusion(v, a)
        return v if v is not None else a

    def act(self, obs, hidden, masks, deterministic: bool = False, uniforms=None):
        """One step: (value (N, 1), action (N,), log_prob (N,), hidden (N, H)).

        Actions are sampled by inverting each row's CDF at ``uniforms`` (N,) in [0, 1): the
        caller owns the randomness (a training run's generator, or one generator per evaluation
        episode), so no global random state is read. Without ``uniforms``, torch's global
        generator draws them.
        """
        out, hidden = self.rnn.step(self.features(obs), hidden, masks)
        dist = Categorical(logits=self.actor(out).float())  # fp32 sampling under autocast too
        if deterministic:
            action = dist.probs.argmax(dim=-1)
        else:
            if uniforms is None:
                uniforms = torch.rand(out.shape[0], device=out.device)
            action = sample_inverse_cdf(dist.probs, uniforms)
        return self.critic(out).float(), action, dist.log_prob(action), hidden.float()

    def value(self, obs, hidden, masks) -> torch.Tensor:
        out, _ = self.rnn.step(self.features(obs), hidden, masks)
        return self.critic(out).float()

    def evaluate_actions(self, obs, hidden, masks, actions):
        """A rollout of T steps x N envs (obs flattened to T * N): values, log-probs, entropy."""
        t_len, n = masks.shape[:2]
        x = self.features(obs).view(t_len, n, -1)
        out, _ = self.rnn.sequence(x, hidden, masks)
        out = out.reshape(t_len * n, -1)
        dist = Categorical(logits=self.actor(out).float())
        return self.critic(out).float(), dist.log_prob(actions), dist.entropy()

    def modality_weights(self) -> dict[str, float]:
        """beta_v and beta_a of a CRFN fusion controller (empty for the other fusions)."""
        if self.learns_betas:
            return {"beta_v": self.fusion.beta_v.item(), "beta_a": self.fusion.beta_a.item()}
        return {}
