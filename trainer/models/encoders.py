"""Encoders exactly as SoundSpaces AV-Nav (``ss_baselines/av_nav/models``).

VisualCNN: Conv(32, 8x8, /4) - ReLU - Conv(64, 4x4, /2) - ReLU - Conv(64, 3x3, /2) - Flatten -
Linear(512) - ReLU, over depth, RGB (scaled to [0, 1]) or both stacked as channels.
AudioCNN: the same layout over the 2-channel spectrogram, with kernels 8/4/3 and strides 4/2/1,
or, when a side of the input is under 30 bins (MP3D's 65x26), kernels 5/3/3 and strides 2/2/1.
Initialisation as habitat: Kaiming-normal weights, zero biases.
"""

from __future__ import annotations

import torch
from torch import nn

OUTPUT_SIZE = 512


def conv_output(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


def init_relu_layers(module: nn.Module) -> None:
    """habitat's init: ``kaiming_normal_(w, nn.init.calculate_gain("relu"))``, zero bias.

    habitat passes the ReLU gain as kaiming's ``a`` (negative slope) argument; we keep that
    exactly, since it sets the scale the published results were trained from.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Conv2d | nn.Linear):
            nn.init.kaiming_normal_(layer.weight, nn.init.calculate_gain("relu"))
            if layer.bias is not None:
                nn.init.constant_(layer.bias, 0.0)


class _SimpleCNN(nn.Module):
    def __init__(self, channels: int, height: int, width: int, kernels, strides):
        super().__init__()
        h, w = height, width
        for k, s in zip(kernels, strides, strict=True):
            h, w = conv_output(h, k, s), conv_output(w, k, s)
        self.cnn = nn.Sequential(
            nn.Conv2d(channels, 32, kernel_size=kernels[0], stride=strides[0]),
            nn.ReLU(True),
            nn.Conv2d(32, 64, kernel_size=kernels[1], stride=strides[1]),
            nn.ReLU(True),
            nn.Conv2d(64, 64, kernel_size=kernels[2], stride=strides[2]),
            nn.Flatten(),
            nn.Linear(64 * h * w, OUTPUT_SIZE),
            nn.ReLU(True),
        )
        self.flat_size = 64 * h * w
        init_relu_layers(self)


class VisualCNN(_SimpleCNN):
    """Depth (B, H, W, 1) and/or RGB (B, H, W, 3) uint8 -> (B, 512)."""

    def __init__(self, depth: bool, rgb: bool, size: int = 128):
        if not (depth or rgb):
            raise ValueError("VisualCNN needs depth, rgb or both")
        self.depth, self.rgb = depth, rgb
        super().__init__(depth + 3 * rgb, size, size, (8, 4, 3), (4, 2, 2))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = []
        if self.rgb:
            parts.append(obs["rgb"].float() / 255.0)
        if self.depth:
            parts.append(obs["depth"])
        x = torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0]
        return self.cnn(x.permute(0, 3, 1, 2))


class AudioCNN(_SimpleCNN):
    """Binaural spectrogram (B, F, T, 2) -> (B, 512)."""

    def __init__(self, freq: int, time: int):
        if min(freq, time) < 30:
            kernels, strides = (5, 3, 3), (2, 2, 1)
        else:
            kernels, strides = (8, 4, 3), (4, 2, 1)
        super().__init__(2, freq, time, kernels, strides)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.cnn(obs["spectrogram"].permute(0, 3, 1, 2))
