"""The segmenter network (issue #17 deliverable 2): a small RGB-D encoder-decoder with
centre-heatmap and offset heads, class-agnostic instances by centre voting (Panoptic-DeepLab,
Cheng et al. CVPR 2020, reduced to one "part" class and an edge-box budget).

Why this design, for bin picking on a CPU edge box:

* **centre + offset voting** instead of a light Mask R-CNN or a YOLO-seg head: one dense
  forward pass, no anchors, no box NMS, no per-ROI mask heads (whose cost grows with the pile);
  class-agnostic by construction (MoPR decides what a part is), so it transfers to parts it
  never saw; touching and overlapping parts of the same kind are separated by where their
  pixels vote, not by a colour or depth edge between them. The post-processing (threshold, a
  max-window NMS, nearest-centre assignment, connected components) is integer / float32
  element-wise work that ``src/segment/`` reproduces bit for bit (``segment_io.json``).
* **pixel embeddings with clustering** would need a clustering step (mean shift, HDBSCAN)
  that is slower and much harder to make bit-exact; Mask R-CNN would be ~40x the FLOPs.
* **network**: a plain-conv U-Net-style encoder to output stride 8 (a 4x4 stride-2 stem and
  two 2x2 stride-2 convs, each level followed by 3x3 convs: pixel-centre aligned; 16 / 32 / 64
  channels), four residual bottleneck context blocks at stride 8 with dilations
  1, 2, 4, 8 (receptive field ~ 250 input px: a whole part and its neighbours, which the
  offsets need), a light FPN decoder (1x1 lateral projections, bilinear x2, add the skip; two
  3x3 convs at stride 4, the shared head trunk, one at stride 2) back to output stride 2
  (320 x 180), and a 1x1 projection to the four output channels: foreground logit, centre
  logit (sigmoid inside
  the model: the contract's ``center`` is a probability), offset dx, dy (output pixels, scaled
  by ``OFFSET_SCALE`` so the raw outputs are O(1)). Plain 3x3 convs + BatchNorm (folded at
  export) + ReLU quantize well to int8 and run fast in ONNX Runtime; depthwise convs would cut
  FLOPs but not time there. Width 1.0: 0.11 M parameters, 0.92 GMAC (1.8 GFLOP) at 640 x 360
  (most of it at output stride 2, where the masks need their resolution; the training budget
  of a shared 2-core CPU, not the parameter count, is what limits the net here).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .io import CHANNELS

#: Encoder channels at output strides 2, 4, 8 (width 1.0).
CHANNELS_S2, CHANNELS_S4, CHANNELS_S8 = 16, 32, 64
#: Kernel of the stride-2 stem conv (even: centred between the two input pixels it halves).
STEM_KERNEL = 4
#: Dilations of the context blocks at stride 8.
CONTEXT_DILATIONS = (1, 2, 4, 8)
#: Decoder channels at output stride 2 (the 1x1 output projection reads these).
HEAD_CHANNELS = 16
#: Offsets are predicted in units of this many output pixels.
OFFSET_SCALE = 4.0
#: Initial centre-logit bias: sigmoid = 0.01 (CenterNet's prior for rare positives).
CENTER_PRIOR_BIAS = -4.6


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1, pad: int | None = None) -> nn.Sequential:
    pad = dilation * (k // 2) if pad is None else pad
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride=stride, padding=pad, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ContextBlock(nn.Module):
    """Residual bottleneck: 1x1 down, dilated 3x3, 1x1 up, add, ReLU."""

    def __init__(self, c: int, dilation: int):
        super().__init__()
        mid = c // 2
        self.body = nn.Sequential(
            conv_bn(c, mid, 1),
            conv_bn(mid, mid, 3, dilation=dilation),
            nn.Conv2d(mid, c, 1, bias=False),
            nn.BatchNorm2d(c),
        )

    def forward(self, x):
        return F.relu(x + self.body(x))


class CenterOffsetNet(nn.Module):
    """rgbd [B, 5, H, W] -> foreground logit [B, 1, H/2, W/2], centre probability
    [B, 1, H/2, W/2], offset [B, 2, H/2, W/2]; H, W multiples of 8."""

    def __init__(self, width: float = 1.0):
        super().__init__()
        self.config = {"width": float(width)}
        c2, c4, c8, ch = (max(4, int(round(c * width))) for c in (CHANNELS_S2, CHANNELS_S4, CHANNELS_S8, HEAD_CHANNELS))
        # Pixel-centre aligned downsampling (output pixel i covers input 2i, 2i + 1, as the
        # targets and the bilinear upsampling assume): 4x4 / stride 2 / pad 1 and 2x2 / stride
        # 2 convs. A 3x3 stride-2 conv would centre output i on input 2i, half an input pixel
        # off per level: 3.5 input px (1.75 output px) at stride 8, which the net then learns
        # to undo through the skips (seen: masks shifted down-right on thin parts).
        self.stem = nn.Sequential(conv_bn(len(CHANNELS), c2, k=STEM_KERNEL, stride=2, pad=(STEM_KERNEL - 2) // 2), conv_bn(c2, c2))
        self.enc4 = nn.Sequential(conv_bn(c2, c4, k=2, stride=2, pad=0), conv_bn(c4, c4))
        self.enc8 = nn.Sequential(conv_bn(c4, c8, k=2, stride=2, pad=0), *[ContextBlock(c8, d) for d in CONTEXT_DILATIONS])
        self.lat8 = conv_bn(c8, c4, 1)
        self.dec4 = nn.Sequential(conv_bn(c4, c4), conv_bn(c4, c4))
        self.lat4 = conv_bn(c4, c2, 1)
        self.dec2 = conv_bn(c2, ch)
        self.out = nn.Conv2d(ch, 4, 1)
        with torch.no_grad():
            self.out.bias.zero_()
            self.out.bias[1] = CENTER_PRIOR_BIAS

    def raw(self, x: torch.Tensor) -> torch.Tensor:
        """The four raw output channels (foreground logit, centre logit, dx, dy / scale)."""
        f2 = self.stem(x)
        f4 = self.enc4(f2)
        f8 = self.enc8(f4)
        d4 = self.dec4(f4 + F.interpolate(self.lat8(f8), scale_factor=2.0, mode="bilinear", align_corners=False))
        d2 = self.dec2(f2 + F.interpolate(self.lat4(d4), scale_factor=2.0, mode="bilinear", align_corners=False))
        return self.out(d2)

    def forward(self, x: torch.Tensor):
        r = self.raw(x)
        return r[:, 0:1], torch.sigmoid(r[:, 1:2]), r[:, 2:4] * OFFSET_SCALE


def build(config: dict) -> CenterOffsetNet:
    return CenterOffsetNet(**config)


def count_macs(model: nn.Module, h: int, w: int) -> int:
    """Multiply-accumulates of the convolutions of one forward pass at h x w."""
    total = 0

    def hook(m, inp, out):
        nonlocal total
        k = m.weight.shape[1] * m.weight.shape[2] * m.weight.shape[3]
        total += out.numel() * k

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model.eval()(torch.zeros(1, len(CHANNELS), h, w))
    for x in hs:
        x.remove()
    return total
