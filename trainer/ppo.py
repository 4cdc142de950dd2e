"""PPO as SoundSpaces configures it (habitat-lab's PPO with a recurrent policy).

``RolloutStorage`` holds T steps of N envs; ``RolloutStorage.compute_returns`` does GAE;
``ppo_update`` is the clipped-surrogate update with a clipped value loss, normalised advantages
and gradient clipping, returning the diagnostics every update logs.
"""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np
import torch
from torch import nn


class NonFinite(ArithmeticError):
    """A PPO update met a NaN or infinite ``what`` (loss, value or gradient) before it changed
    the weights with it: the run stops there (train.py says at which update)."""

    def __init__(self, what: str, value: float):
        self.what = what
        self.value = "NaN" if value != value else "infinite"
        super().__init__(f"{what} became {self.value}")


def _finite(what: str, tensor: torch.Tensor) -> None:
    """Raise NonFinite unless every element of ``tensor`` is finite (one device sync)."""
    tensor = tensor.detach()
    if not bool(torch.isfinite(tensor).all()):
        bad = tensor[~torch.isfinite(tensor)].flatten()[0]
        raise NonFinite(what, float(bad))


class RolloutStorage:
    """Observations (T+1), hidden states (T+1), actions, log-probs, values, rewards, masks.

    ``masks[t]`` is 0 where the observation at t starts an episode (the GRU state is reset).
    """

    def __init__(
        self, steps: int, envs: int, obs_shapes: dict, obs_dtypes: dict, hidden: int, device
    ):
        self.steps, self.envs = steps, envs
        self.obs = {
            k: torch.zeros((steps + 1, envs, *shape), dtype=obs_dtypes[k], device=device)
            for k, shape in obs_shapes.items()
        }
        self.hidden = torch.zeros(steps + 1, envs, hidden, device=device)
        self.rewards = torch.zeros(steps, envs, 1, device=device)
        self.values = torch.zeros(steps + 1, envs, 1, device=device)
        self.returns = torch.zeros(steps + 1, envs, 1, device=device)
        self.log_probs = torch.zeros(steps, envs, 1, device=device)
        self.actions = torch.zeros(steps, envs, dtype=torch.long, device=device)
        self.masks = torch.ones(steps + 1, envs, 1, device=device)
        self.step = 0

    def insert(self, obs: dict, hidden, actions, log_probs, values, rewards, masks) -> None:
        t = self.step
        for k, v in obs.items():
            self.obs[k][t + 1].copy_(v)
        self.hidden[t + 1].copy_(hidden)
        self.actions[t].copy_(actions)
        self.log_probs[t].copy_(log_probs.view(-1, 1))
        self.values[t].copy_(values)
        self.rewards[t].copy_(rewards)
        self.masks[t + 1].copy_(masks)
        self.step = t + 1

    def after_update(self) -> None:
        """The last observation, state and mask start the next rollout."""
        for v in self.obs.values():
            v[0].copy_(v[-1])
        self.hidden[0].copy_(self.hidden[-1])
        self.masks[0].copy_(self.masks[-1])
        self.step = 0

    def compute_returns(self, next_value: torch.Tensor, gamma: float, lam: float) -> None:
        """Generalised advantage estimation; returns = advantages + values."""
        self.values[-1] = next_value
        gae = torch.zeros_like(next_value)
        for t in reversed(range(self.steps)):
            not_done = self.masks[t + 1]
            delta = self.rewards[t] + gamma * self.values[t + 1] * not_done - self.values[t]
            gae = delta + gamma * lam * not_done * gae
            self.returns[t] = gae + self.values[t]

    def minibatches(self, advantages: torch.Tensor, num_mini_batch: int, generator=None):
        """Recurrent minibatches: whole rollouts of a subset of envs, flattened T x n."""
        perm = torch.randperm(self.envs, generator=generator)
        for idx in perm.chunk(num_mini_batch):
            t = self.steps
            yield {
                "obs": {k: v[:t, idx].flatten(0, 1) for k, v in self.obs.items()},
                "hidden": self.hidden[0, idx],
                "masks": self.masks[:t, idx],
                "actions": self.actions[:, idx].flatten(0, 1),
                "old_log_probs": self.log_probs[:, idx].flatten(0, 1).squeeze(-1),
                "old_values": self.values[:t, idx].flatten(0, 1),
                "returns": self.returns[:t, idx].flatten(0, 1),
                "advantages": advantages[:, idx].flatten(0, 1),
            }


def make_optimizer(policy: nn.Module, lr: float, eps: float) -> torch.optim.Adam:
    """SoundSpaces' Adam, fused: one kernel for all parameters instead of a loop over them, the
    same updates to 1e-8 (docs/BENCHMARKS.md, "Recurrence and optimiser")."""
    return torch.optim.Adam(policy.parameters(), lr=lr, eps=eps, fused=True)


def bf16_autocast(policy: nn.Module, bf16: bool):
    """bf16 autocast on the policy's device, or nothing: weights, optimiser state and the
    losses stay fp32 either way."""
    if not bf16:
        return nullcontext()
    return torch.autocast(next(policy.parameters()).device.type, dtype=torch.bfloat16)


def explained_variance(values: torch.Tensor, returns: torch.Tensor) -> float:
    """1 - Var(returns - values) / Var(returns): 1 is a perfect critic, 0 a constant one."""
    var = returns.var()
    return float("nan") if var == 0 else float(1 - (returns - values).var() / var)


def ppo_update(
    policy: nn.Module,
    optimizer: torch.optim.Optimizer,
    storage: RolloutStorage,
    clip: float,
    epochs: int,
    num_mini_batch: int,
    value_loss_coef: float,
    entropy_coef: float,
    max_grad_norm: float,
    bf16: bool = False,
    clip_value_loss: bool = True,
    generator: torch.Generator | None = None,
) -> dict[str, float]:
    """One PPO update over the rollout; returns the mean losses and diagnostics.

    ``generator`` shuffles the mini-batches (the run's own, so a resumed run replays them).
    A NaN or infinite value, loss or gradient raises ``NonFinite`` before ``optimizer.step``
    takes it: weights already poisoned would be checkpointed and the run would train on NaNs.
    """
    _finite("value", storage.values)
    advantages = storage.returns[:-1] - storage.values[:-1]
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-5)
    stats: dict[str, list[float]] = {
        k: [] for k in ("policy", "value", "entropy", "kl", "clipfrac")
    }
    autocast = bf16_autocast(policy, bf16)
    for _ in range(epochs):
        for batch in storage.minibatches(advantages, num_mini_batch, generator):
            with autocast:
                values, log_probs, entropy = policy.evaluate_actions(
                    batch["obs"], batch["hidden"], batch["masks"], batch["actions"]
                )
            values, log_probs, entropy = values.float(), log_probs.float(), entropy.float()
            adv = batch["advantages"].squeeze(-1)
            log_ratio = log_probs - batch["old_log_probs"]
            ratio = torch.exp(log_ratio)
            surrogate = torch.min(ratio * adv, torch.clamp(ratio, 1 - clip, 1 + clip) * adv)
            action_loss = -surrogate.mean()
            value_error = (values - batch["returns"]).pow(2)
            if clip_value_loss:
                # habitat-lab's clip: each update moves a state's value by at most +-clip,
                # which makes a critic slow to learn returns of size 10 (the success reward).
                old_values = batch["old_values"]
                clipped = old_values + (values - old_values).clamp(-clip, clip)
                value_error = torch.max(value_error, (clipped - batch["returns"]).pow(2))
            value_loss = 0.5 * value_error.mean()
            entropy_mean = entropy.mean()
            loss = value_loss * value_loss_coef + action_loss - entropy_mean * entropy_coef
            _finite("value", values)
            _finite("loss", loss)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = nn.utils.clip_grad_norm_(policy.parameters(), max_grad_norm)
            _finite("gradient", grad_norm)
            optimizer.step()
            with torch.no_grad():
                stats["policy"].append(float(action_loss))
                stats["value"].append(float(value_loss))
                stats["entropy"].append(float(entropy_mean))
                stats["kl"].append(float(((ratio - 1) - log_ratio).mean()))
                stats["clipfrac"].append(float(((ratio - 1).abs() > clip).float().mean()))
    return {
        "loss/policy": float(np.mean(stats["policy"])),
        "loss/value": float(np.mean(stats["value"])),
        "loss/entropy": float(np.mean(stats["entropy"])),
        "ppo/approx_kl": float(np.mean(stats["kl"])),
        "ppo/clip_fraction": float(np.mean(stats["clipfrac"])),
        "ppo/explained_variance": explained_variance(storage.values[:-1], storage.returns[:-1]),
    }
