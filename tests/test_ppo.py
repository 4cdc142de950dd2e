"""PPO on problems whose answers are known: a two-armed bandit and a short corridor."""

import numpy as np
import pytest
import torch
from torch import nn
from torch.distributions import Categorical

from trainer.ppo import RolloutStorage, explained_variance, ppo_update


class TablePolicy(nn.Module):
    """A non-recurrent policy over one-hot states with the AudioNavPolicy interface."""

    def __init__(self, states: int, actions: int):
        super().__init__()
        self.logits = nn.Linear(states, actions)
        self.critic = nn.Linear(states, 1)
        nn.init.zeros_(self.logits.weight)
        nn.init.zeros_(self.critic.weight)

    def _dist(self, obs):
        return Categorical(logits=self.logits(obs["state"])), self.critic(obs["state"])

    def act(self, obs, hidden, masks, deterministic=False):
        dist, value = self._dist(obs)
        action = dist.sample()
        return value, action, dist.log_prob(action), hidden

    def value(self, obs, hidden, masks):
        return self._dist(obs)[1]

    def evaluate_actions(self, obs, hidden, masks, actions):
        dist, value = self._dist(obs)
        return value, dist.log_prob(actions), dist.entropy()


@pytest.fixture(autouse=True)
def one_thread():
    # Tiny tensors: thread hand-offs would cost more than the arithmetic.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def run_ppo(env_step, states, actions, steps=16, envs=8, updates=40, gamma=0.99, lr=0.05):
    torch.manual_seed(0)
    policy = TablePolicy(states, actions)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    storage = RolloutStorage(steps, envs, {"state": (states,)}, {"state": torch.float32}, 1, "cpu")
    state = np.zeros(envs, dtype=np.int64)
    storage.obs["state"][0] = torch.nn.functional.one_hot(torch.as_tensor(state), states).float()
    for _ in range(updates):
        for t in range(steps):
            with torch.no_grad():
                value, action, logp, h = policy.act(
                    {"state": storage.obs["state"][t]}, storage.hidden[t], storage.masks[t]
                )
            state, reward, done = env_step(state, action.numpy())
            obs = torch.nn.functional.one_hot(torch.as_tensor(state), states).float()
            storage.insert(
                {"state": obs},
                h,
                action,
                logp,
                value,
                torch.as_tensor(reward, dtype=torch.float32).view(-1, 1),
                torch.as_tensor(~done, dtype=torch.float32).view(-1, 1),
            )
        with torch.no_grad():
            nxt = policy.value({"state": storage.obs["state"][-1]}, None, None)
        storage.compute_returns(nxt, gamma, 0.95)
        stats = ppo_update(policy, opt, storage, 0.2, 4, 2, 0.5, 0.0, 0.5)
        storage.after_update()
    return policy, stats


def test_two_armed_bandit_learns_the_better_arm_and_its_value():
    def bandit(state, action):  # arm 1 pays 1, arm 0 pays 0.2; every pull ends the episode
        reward = np.where(action == 1, 1.0, 0.2)
        return np.zeros_like(state), reward, np.ones(len(state), dtype=bool)

    policy, stats = run_ppo(bandit, states=1, actions=2)
    obs = {"state": torch.ones(1, 1)}
    probs = torch.softmax(policy.logits(obs["state"]), -1)[0]
    assert probs[1] > 0.95
    assert policy.critic(obs["state"]).item() == pytest.approx(1.0, abs=0.1)
    assert stats["ppo/approx_kl"] >= 0 and 0 <= stats["ppo/clip_fraction"] <= 1


def test_corridor_values_are_discounted_rewards():
    length, gamma = 4, 0.9

    def corridor(state, action):  # action 1 moves right, 0 stays; reaching the end pays 1
        nxt = np.where(action == 1, state + 1, state)
        done = nxt == length
        reward = done.astype(np.float64)
        return np.where(done, 0, nxt), reward, done

    policy, _ = run_ppo(corridor, states=length + 1, actions=2, gamma=gamma, updates=60)
    eye = torch.eye(length + 1)
    values = policy.critic(eye[:length]).detach().squeeze(-1).numpy()
    right = torch.softmax(policy.logits(eye[:length]), -1)[:, 1].detach().numpy()
    assert (right > 0.9).all()
    expected = gamma ** (length - 1 - np.arange(length))  # 0.729, 0.81, 0.9, 1.0
    assert np.allclose(values, expected, atol=0.1)


def test_gae_by_hand():
    storage = RolloutStorage(3, 1, {"x": (1,)}, {"x": torch.float32}, 1, "cpu")
    storage.rewards[:, 0, 0] = torch.tensor([1.0, 0.0, 2.0])
    storage.values[:3, 0, 0] = torch.tensor([0.5, 0.4, 0.3])
    storage.masks[1:, 0, 0] = torch.tensor([1.0, 0.0, 1.0])  # the episode ends after step 1
    storage.compute_returns(torch.tensor([[0.7]]), gamma=0.9, lam=0.8)
    d2 = 2.0 + 0.9 * 0.7 - 0.3
    d1 = 0.0 - 0.4  # done after step 1: no bootstrap
    d0 = 1.0 + 0.9 * 0.4 - 0.5
    adv = [d0 + 0.9 * 0.8 * d1, d1, d2]
    assert storage.returns[:3, 0, 0].tolist() == pytest.approx(
        [a + v for a, v in zip(adv, [0.5, 0.4, 0.3], strict=True)]
    )
    assert explained_variance(torch.tensor([1.0, 2.0]), torch.tensor([1.0, 2.0])) == 1.0


@pytest.mark.parametrize("what", ["value", "loss", "gradient"])
def test_a_non_finite_value_loss_or_gradient_stops_the_update_before_the_weights_change(what):
    """A NaN value (rollout), loss (rewards) or infinite gradient (a weight's hook) raises
    NonFinite naming it, and optimizer.step never runs: the weights are as before."""
    from trainer.ppo import NonFinite

    torch.manual_seed(0)
    policy = TablePolicy(2, 2)
    opt = torch.optim.Adam(policy.parameters(), lr=0.1)
    storage = RolloutStorage(4, 2, {"state": (2,)}, {"state": torch.float32}, 1, "cpu")
    storage.obs["state"][:] = torch.tensor([1.0, 0.0])
    storage.rewards[:] = 1.0
    if what == "value":
        storage.values[1, 0] = float("nan")
    elif what == "loss":
        storage.rewards[2, 1] = float("nan")
    else:
        policy.critic.weight.register_hook(lambda g: g * float("inf"))
    storage.compute_returns(torch.zeros(2, 1), 0.99, 0.95)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    with pytest.raises(NonFinite, match=f"^{what} became (NaN|infinite)$"):
        ppo_update(policy, opt, storage, 0.2, 1, 1, 0.5, 0.0, 0.5)
    assert all(torch.equal(v, before[k]) for k, v in policy.state_dict().items())
