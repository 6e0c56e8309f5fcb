"""The siamese perceptual metric (paper Sec. III-C, Fig. 6a; DESIGN Sec. 6) and the general
perceptual metric baseline.

``SiameseMetric``: one encoder with shared weights for both streams (I_r = [depth, shading],
I_g = [gray, sharpened gray]); the encoder is Zhao et al.'s (ECCV'22, reference/algorithms.md
Sec. 2: no normalization layers, bias-free 3x3 convs, residual blocks) with its input widened
to 2 channels; the outputs of its last three layers (32x32, 16x16, 13x13) are each
L2-normalized per pixel over channels ("normalization"), projected by a 1x1 conv, and compared
between the streams by per-pixel cosine similarity; s_0 is the mean over pixels and scales.

Deviations, all deliberate: channel widths are scaled by ``width`` (1.0 = Zhao's 32/64/128;
the shipped model uses 0.25 so that training runs on a CPU in minutes); Zhao's LocalNorm2d
input layer is left out, because the inputs are already normalized by the contract's affine
preparation and local contrast normalization divides by ~0 on the flat background of renders.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: Guards the per-pixel norms (features of a background region can be ~0).
NORM_EPS = 1e-6


def conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class ResidualBlock(nn.Module):
    """conv3x3(s) -> ReLU -> conv3x3 -> ReLU, plus the input (1x1 conv with stride s when the
    shape changes), then ReLU (Zhao et al., norm_fn='none')."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = conv3x3(cin, cout, stride)
        self.conv2 = conv3x3(cout, cout)
        self.shortcut = None
        if stride != 1 or cin != cout:
            self.shortcut = nn.Conv2d(cin, cout, 1, stride=stride, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.conv2(F.relu(self.conv1(x))))
        s = x if self.shortcut is None else self.shortcut(x)
        return F.relu(s + y)


class Encoder(nn.Module):
    """Zhao et al.'s encoder; returns the outputs of its last three layers."""

    def __init__(self, in_channels: int = 2, width: float = 1.0):
        super().__init__()
        c1, c2, c3 = (max(1, round(c * width)) for c in (32, 64, 128))
        self.channels = c3
        self.stem = nn.Sequential(conv3x3(in_channels, c1), nn.ReLU())
        self.resblock_1 = nn.Sequential(ResidualBlock(c1, c1), ResidualBlock(c1, c2, 2), ResidualBlock(c2, c2))
        self.resblock_2 = nn.Sequential(ResidualBlock(c2, c3, 2), ResidualBlock(c3, c3))
        self.resblock_3 = nn.Sequential(ResidualBlock(c3, c3, 2), ResidualBlock(c3, c3))
        self.conv_4 = nn.Conv2d(c3, c3, 4, bias=False)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        out1 = self.resblock_1(self.stem(x))
        out2 = self.resblock_2(out1)  # C x 32 x 32
        out3 = self.resblock_3(out2)  # C x 16 x 16
        out4 = self.conv_4(out3)  # C x 13 x 13
        return [out2, out3, out4]


def l2_normalize(x: torch.Tensor) -> torch.Tensor:
    """Per-pixel unit length over channels."""
    return x / torch.sqrt((x * x).sum(dim=1, keepdim=True) + NORM_EPS * NORM_EPS)


def cosine_map_mean(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean over pixels of the per-pixel cosine similarity of [N, C, H, W] maps -> [N]."""
    return (l2_normalize(a) * l2_normalize(b)).sum(dim=1).mean(dim=(1, 2))


class SiameseMetric(nn.Module):
    """s_0(I_r, I_g) in [-1, 1]: higher = the rendered poses match the image better."""

    def __init__(self, width: float = 0.25, feature_dim: int | None = None):
        super().__init__()
        self.config = {"kind": "siamese", "width": width, "feature_dim": feature_dim}
        self.encoder = Encoder(2, width)
        c = self.encoder.channels
        d = feature_dim or c
        self.project = nn.ModuleList(nn.Conv2d(c, d, 1, bias=False) for _ in range(3))

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Multi-scale features of one stream [N, 2, 128, 128]."""
        return [p(l2_normalize(f)) for p, f in zip(self.project, self.encoder(x))]

    @staticmethod
    def score_features(fr: list[torch.Tensor], fi: list[torch.Tensor]) -> torch.Tensor:
        """s_0 from the two streams' features: mean over scales of the mean per-pixel cosine."""
        return torch.stack([cosine_map_mean(r, i) for r, i in zip(fr, fi)], dim=0).mean(dim=0)

    def forward(self, render: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        return self.score_features(self.features(render), self.features(image))

    def score_windows(self, render: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        """Scores of B windows of K samples: render [B, K, 2, H, W], image [B, 2, H, W] ->
        [B, K]; the image stream runs once per window."""
        b, k = render.shape[:2]
        fr = self.features(render.flatten(0, 1))
        fi = [f.repeat_interleave(k, dim=0) for f in self.features(image)]
        return self.score_features(fr, fi).reshape(b, k)


#: torchvision ``alexnet.features`` layer list; LPIPS taps the ReLUs at these indices.
ALEXNET_TAPS = (1, 4, 7, 9, 11)


def alexnet_features() -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(3, 64, 11, stride=4, padding=2), nn.ReLU(), nn.MaxPool2d(3, 2),
        nn.Conv2d(64, 192, 5, padding=2), nn.ReLU(), nn.MaxPool2d(3, 2),
        nn.Conv2d(192, 384, 3, padding=1), nn.ReLU(),
        nn.Conv2d(384, 256, 3, padding=1), nn.ReLU(),
        nn.Conv2d(256, 256, 3, padding=1), nn.ReLU(),
    )  # fmt: skip


class GeneralPerceptualMetric(nn.Module):
    """The general perceptual metric baseline (GPM; Chen et al. ECCV'22 after Zhang et al.'s
    LPIPS, reference/algorithms.md Sec. 1): AlexNet features at relu1..relu5, unit-normalized
    over channels, E = sum over layers of the mean over pixels of ||f_r - f_g||_2, score = -E.

    Chen et al. use ImageNet-trained AlexNet features without LPIPS's learned linear layers.
    No model hub is reachable here, so the weights are *random* (PyTorch's default init from a
    fixed seed): LPIPS's "random network" reading, never trained. It compares the rendered
    shading (channel 1 of I_r) with the camera gray (channel 0 of I_g), each repeated to 3
    channels, at the contract's 128 x 128."""

    def __init__(self, seed: int = 0):
        super().__init__()
        self.config = {"kind": "gpm", "seed": seed}
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.features = alexnet_features()
        for p in self.parameters():
            p.requires_grad_(False)

    def taps(self, x: torch.Tensor) -> list[torch.Tensor]:
        out = []
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i in ALEXNET_TAPS:
                out.append(l2_normalize(x))
        return out

    def forward(self, render: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        r = self.taps(render[:, 1:2].repeat(1, 3, 1, 1))
        g = self.taps(image[:, 0:1].repeat(1, 3, 1, 1))
        dist = [torch.sqrt(((a - b) ** 2).sum(dim=1) + NORM_EPS * NORM_EPS).mean(dim=(1, 2)) for a, b in zip(r, g)]
        return -torch.stack(dist, 0).sum(0)

    def score_windows(self, render: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        b, k = render.shape[:2]
        img = image[:, None].expand(b, k, *image.shape[1:]).reshape(b * k, *image.shape[1:])
        return self.forward(render.reshape(b * k, *render.shape[2:]), img).reshape(b, k)


def build(config: dict) -> nn.Module:
    """A model from its ``config`` (as saved in checkpoints)."""
    if config["kind"] == "siamese":
        return SiameseMetric(width=config["width"], feature_dim=config.get("feature_dim"))
    if config["kind"] == "gpm":
        return GeneralPerceptualMetric(seed=config["seed"])
    raise ValueError(f"unknown model kind {config['kind']!r}")
