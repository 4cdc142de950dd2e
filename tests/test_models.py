"""Networks: SoundSpaces parameter counts, CRFN's equations by hand, masking of the GRU."""

import numpy as np
import pytest
import torch

from trainer.fusions import FUSIONS
from trainer.models.fusion import CRFNFusion, CRFNNoFCFusion, make_fusion
from trainer.models.gru import gru_sequence, gru_step
from trainer.models.policy import AudioNavPolicy

REPLICA = {"depth": (128, 128, 1), "spectrogram": (65, 69, 2)}
MP3D = {"depth": (128, 128, 1), "spectrogram": (65, 26, 2)}


def count(module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_soundspaces_parameter_counts():
    assert count(AudioNavPolicy(REPLICA, "concat")) == 4_346_693
    assert count(AudioNavPolicy(MP3D, "concat")) == 4_952_453


def test_crfn_adds_exactly_u_v_u_a_two_layernorms_and_two_scalars():
    base = dict(AudioNavPolicy(REPLICA, "concat").named_parameters())
    crfn = dict(AudioNavPolicy(REPLICA, "crfn").named_parameters())
    extra = {k: v for k, v in crfn.items() if k not in base}
    assert set(base) <= set(crfn)
    assert sorted(extra) == sorted(
        [
            "fusion.interaction.u_v.0.weight",
            "fusion.interaction.u_v.0.bias",
            "fusion.interaction.u_a.0.weight",
            "fusion.interaction.u_a.0.bias",
            "fusion.norm_v.weight",
            "fusion.norm_v.bias",
            "fusion.norm_a.weight",
            "fusion.norm_a.bias",
            "fusion.beta_v",
            "fusion.beta_a",
        ]
    )
    assert sum(v.numel() for v in extra.values()) == 2 * (512 * 512 + 512) + 2 * 2 * 512 + 2
    assert (
        count(AudioNavPolicy(REPLICA, "crfn")) - count(AudioNavPolicy(REPLICA, "concat")) == 527_362
    )


def layer_norm(x: np.ndarray) -> np.ndarray:
    return (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + 1e-5)


def test_crfn_forward_matches_algorithm_1_by_hand():
    torch.manual_seed(0)
    fusion = CRFNFusion(size=4, beta_init=0.3)
    v = torch.randn(3, 4)
    a = torch.randn(3, 4)
    out = fusion(v, a).detach().numpy()
    p = {k: t.detach().numpy() for k, t in fusion.named_parameters()}
    vn, an = v.numpy(), a.numpy()
    u_v = np.maximum(vn @ p["interaction.u_v.0.weight"].T + p["interaction.u_v.0.bias"], 0)
    u_a = np.maximum(an @ p["interaction.u_a.0.weight"].T + p["interaction.u_a.0.bias"], 0)
    h = 0.5 * (u_v + u_a)  # h_interact
    v_hat = np.tanh(layer_norm(vn) + 0.3 * h)
    a_hat = np.tanh(layer_norm(an) + 0.3 * h)
    assert np.allclose(out, np.concatenate([v_hat, a_hat], axis=1), atol=1e-6)
    # No fusion controller: v + h and a + h, nothing else.
    nofc = CRFNNoFCFusion(size=4)
    nofc.interaction.load_state_dict(fusion.interaction.state_dict())
    assert np.allclose(nofc(v, a).detach().numpy(), np.concatenate([vn + h, an + h], 1), atol=1e-6)


def test_betas_start_at_beta_init_and_learn():
    policy = AudioNavPolicy(REPLICA, "crfn", beta_init=0.1)
    assert policy.modality_weights() == pytest.approx({"beta_v": 0.1, "beta_a": 0.1})
    obs = {"depth": torch.rand(2, 128, 128, 1), "spectrogram": torch.rand(2, 65, 69, 2)}
    value, _, _, _ = policy.act(obs, torch.zeros(2, 512), torch.ones(2, 1))
    value.sum().backward()
    assert policy.fusion.beta_v.grad is not None and policy.fusion.beta_v.grad != 0
    assert policy.fusion.beta_a.grad is not None and policy.fusion.beta_a.grad != 0


def test_concat_ln_normalises_each_modality_and_learns_no_beta():
    torch.manual_seed(0)
    v, a = 3.0 + 5.0 * torch.randn(4, 512), -2.0 + 0.1 * torch.randn(4, 512)
    out = make_fusion("concat-ln")(v, a)
    for half in (out[:, :512], out[:, 512:]):  # LayerNorm starts at weight 1, bias 0
        assert half.mean(-1).abs().max() < 1e-5
        assert half.std(-1, unbiased=False).sub(1).abs().max() < 1e-3
    assert torch.allclose(out[:, :512], torch.nn.functional.layer_norm(v, (512,)), atol=1e-6)
    policy = AudioNavPolicy({"depth": (128, 128, 1), "spectrogram": (65, 69, 2)}, "concat-ln")
    assert policy.modality_weights() == {}
    assert count(policy.fusion) == 4 * 512  # two LayerNorms: weight + bias each


def test_fusion_kinds_and_single_modality_agents():
    for kind in FUSIONS:
        assert make_fusion(kind).output_size == 1024
        out = make_fusion(kind)(torch.randn(5, 512), torch.randn(5, 512))
        assert out.shape == (5, 1024)
    with pytest.raises(ValueError, match="fusion='nope'"):
        make_fusion("nope")
    deaf = AudioNavPolicy({"depth": (128, 128, 1)})
    blind = AudioNavPolicy({"spectrogram": (65, 69, 2)})
    assert deaf.audio_encoder is None and blind.visual_encoder is None
    assert deaf.rnn.gru.input_size == 512 == blind.rnn.gru.input_size
    with pytest.raises(ValueError, match="needs both modalities"):
        AudioNavPolicy({"depth": (128, 128, 1)}, "crfn")


def test_rollout_sequence_equals_stepping_with_resets():
    torch.manual_seed(1)
    policy = AudioNavPolicy({"spectrogram": (65, 26, 2)})
    t_len, n = 6, 3
    obs = {"spectrogram": torch.rand(t_len * n, 65, 26, 2)}
    masks = torch.ones(t_len, n, 1)
    masks[0] = 0
    masks[3, 1] = 0  # env 1 starts a new episode at t = 3
    actions = torch.randint(0, 4, (t_len * n,))
    values, log_probs, _ = policy.evaluate_actions(obs, torch.randn(n, 512), masks, actions)
    h = torch.zeros(n, 512)
    stepped = []
    for t in range(t_len):
        step_obs = {"spectrogram": obs["spectrogram"].view(t_len, n, 65, 26, 2)[t]}
        out, h = policy.rnn.step(policy.features(step_obs), h, masks[t])
        stepped.append(policy.critic(out))
    assert torch.allclose(values, torch.cat(stepped), atol=1e-5)
    assert log_probs.shape == (t_len * n,)


def _nn_gru_with_resets(gru, x, h, masks):
    """torch.nn.GRU one step at a time, the state zeroed where masks is 0: the reference."""
    outs = []
    for t in range(x.shape[0]):
        out, hn = gru(x[t : t + 1], (h * masks[t]).unsqueeze(0))
        h = hn.squeeze(0)
        outs.append(out)
    return torch.cat(outs), h


def test_gru_sequence_equals_nn_gru_outputs_and_gradients():
    torch.manual_seed(3)
    gru = torch.nn.GRU(24, 16)
    t_len, n = 9, 4
    x = torch.randn(t_len, n, 24, requires_grad=True)
    h0 = torch.randn(n, 16, requires_grad=True)
    masks = torch.ones(t_len, n, 1)
    masks[0, 2] = masks[4, 1] = masks[4, 3] = masks[7, 0] = 0
    weights = torch.randn(t_len, n, 16)
    results = []
    for fn in (_nn_gru_with_resets, gru_sequence):
        gru.zero_grad()
        x.grad = h0.grad = None
        out, h_last = fn(gru, x, h0, masks)
        ((out * weights).sum() + h_last.square().sum()).backward()
        grads = [x.grad.clone(), h0.grad.clone()] + [p.grad.clone() for p in gru.parameters()]
        results.append((out.detach(), h_last.detach(), grads))
    (out_a, h_a, grads_a), (out_b, h_b, grads_b) = results
    assert torch.allclose(out_a, out_b, atol=1e-6)
    assert torch.allclose(h_a, h_b, atol=1e-6)
    assert h0.grad.abs().sum() > 0  # the first steps without a reset carry h0's gradient
    for a, b in zip(grads_a, grads_b, strict=True):
        assert torch.allclose(a, b, atol=1e-5), (a - b).abs().max()
    # a reset cuts the gradient: env 2 is reset at t = 0, so h0[2] gets none
    assert torch.all(grads_b[1][2] == 0)
    step = gru_step(gru, x[0].detach(), h0.detach(), masks[0])
    assert torch.allclose(step, out_a[0], atol=1e-6)


def test_gru_sequence_under_bf16_autocast_equals_its_steps():
    torch.manual_seed(4)
    gru = torch.nn.GRU(32, 16)
    x, h = torch.randn(5, 3, 32), torch.randn(3, 16)
    masks = torch.ones(5, 3, 1)
    masks[2, 0] = 0
    with torch.autocast("cpu", dtype=torch.bfloat16), torch.no_grad():
        out, _ = gru_sequence(gru, x, h, masks)
        for t in range(5):
            h = gru_step(gru, x[t], h, masks[t])
            assert h.dtype == torch.float32
            assert torch.allclose(h, out[t], atol=1e-6)


def test_crfn_fixed_is_crfn_whose_betas_never_train(tmp_path):
    from trainer.models.fusion import CRFNFixedFusion

    torch.manual_seed(0)
    fixed = CRFNFixedFusion(size=8, beta_init=0.3)
    crfn = CRFNFusion(size=8, beta_init=0.3)
    crfn.load_state_dict(fixed.state_dict())  # the same names: a checkpoint reads either way
    v, a = torch.randn(4, 8), torch.randn(4, 8)
    assert torch.allclose(fixed(v, a), crfn(v, a))
    assert "beta_v" not in dict(fixed.named_parameters()) and "beta_v" in dict(fixed.state_dict())
    optimizer = torch.optim.Adam(fixed.parameters(), lr=0.1)
    for _ in range(3):
        optimizer.zero_grad()
        fixed(v, a).square().sum().backward()
        optimizer.step()
    assert (fixed.beta_v.item(), fixed.beta_a.item()) == pytest.approx((0.3, 0.3))
    policy = AudioNavPolicy(REPLICA, "crfn-fixed")
    assert count(policy) == count(AudioNavPolicy(REPLICA, "crfn")) - 2  # the two betas
    assert policy.modality_weights() == {}  # nothing learned to plot


def test_concat_matched_has_crfn_s_parameters_each_layer_on_its_own_modality():
    torch.manual_seed(0)
    fusion = make_fusion("concat-matched", size=6)
    v, a = torch.randn(3, 6), torch.randn(3, 6)
    p = {k: t.detach() for k, t in fusion.named_parameters()}

    def own(x, m):
        return x + torch.relu(x @ p[f"own.{m}.0.weight"].T + p[f"own.{m}.0.bias"])

    assert torch.allclose(fusion(v, a), torch.cat([own(v, "u_v"), own(a, "u_a")], -1))
    # Changing the audio leaves the visual half alone: no cross-modal path.
    assert torch.equal(fusion(v, a + 1)[:, :6], fusion(v, a)[:, :6])
    crfn, concat = count(AudioNavPolicy(REPLICA, "crfn")), count(AudioNavPolicy(REPLICA, "concat"))
    matched = count(AudioNavPolicy(REPLICA, "concat-matched"))
    assert abs(matched - crfn) / crfn < 0.01 and matched - concat == 2 * (512 * 512 + 512)
    assert crfn / concat == pytest.approx(1.121, abs=1e-3)  # CRFN's 12 % more


@pytest.mark.parametrize("fusion", ["crfn-fixed", "concat-matched"])
def test_the_controls_train_a_smoke_run(fusion, tmp_path):
    from trainer.presets import PRESETS, preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    sink = JsonlSink(tmp_path)
    result = train(preset_config("smoke", fusion=fusion), tmp_path, sink)
    sink.close()
    assert result.status == "finished"
    assert PRESETS[f"replica-depth-{fusion}-quick"]["config"]["fusion"] == fusion
