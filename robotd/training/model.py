"""The paper's localization CNN in torch (Dikairono et al. 2020, section 3.4), any input size.

Four times [conv K=32, F=4, S=1, P=0; ReLU; max-pool 2x2 stride 2], then dense 256 and
dense ``n_classes`` (108). The paper's input is 360x360x3; on this project's 2 CPU cores we
train a smaller input (the same layers, fewer pixels) and keep 360 for timing and for a
machine with a GPU. Eq. 10-11 give each conv's output size: ``W_out = (W_in - F + 2P)/S + 1``.

The network returns *logits*; the softmax of the paper's last layer is applied in the
exported ONNX graph (:mod:`robotd.training.export`), so the run time reads probabilities.

``heading_input=True`` is our extension (the ablation's "heading as an extra input"): the
gyro heading enters as (cos θ_f, sin θ_f) concatenated to the flattened conv features,
instead of being drawn into the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

PAPER_INPUT_PX = 360
PAPER_FILTERS = 32  # K
PAPER_KERNEL = 4  # F
PAPER_BLOCKS = 4
PAPER_DENSE = 256


def conv_stack_output_px(
    input_px: int, blocks: int = PAPER_BLOCKS, kernel: int = PAPER_KERNEL
) -> int:
    """Side of the feature map after ``blocks`` x [conv (eq. 10, S=1, P=0), max-pool 2/2].

    Raises ValueError when the input is too small for the stack (a side would reach 0).
    """
    side = input_px
    for _ in range(blocks):
        side = side - kernel + 1  # eq. 10 with S = 1, P = 0
        side //= 2  # max-pool 2x2, stride 2 (floor, as Keras and torch do)
        if side < 1:
            raise ValueError(
                f"input {input_px} px is too small for {blocks} conv({kernel})+pool blocks; "
                f"use at least {min_input_px(blocks, kernel)} px"
            )
    return side


def min_input_px(blocks: int = PAPER_BLOCKS, kernel: int = PAPER_KERNEL) -> int:
    """Smallest square input that leaves a 1x1 feature map after the stack."""
    side = 1
    for _ in range(blocks):
        side = side * 2 + kernel - 1
    return side


@dataclass(frozen=True)
class ArchSpec:
    """What fixes the network's shape; stored in checkpoints and the ONNX metadata."""

    input_px: int = 96
    n_classes: int = 108
    heading_input: bool = False
    filters: int = PAPER_FILTERS
    dense: int = PAPER_DENSE

    @property
    def feature_px(self) -> int:
        """Side of the last feature map (19 for the paper's 360 px input)."""
        return conv_stack_output_px(self.input_px)


class PaperCnn(nn.Module):
    """The section 3.4 network. Input: float32 NCHW BGR in [0, 1] (and heading (N, 2))."""

    def __init__(self, spec: ArchSpec) -> None:
        super().__init__()
        self.spec = spec
        layers: list[nn.Module] = []
        channels = 3
        for _ in range(PAPER_BLOCKS):
            layers += [
                nn.Conv2d(channels, spec.filters, kernel_size=PAPER_KERNEL, stride=1, padding=0),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(kernel_size=2, stride=2),
            ]
            channels = spec.filters
        self.features = nn.Sequential(*layers)
        flat = spec.filters * spec.feature_px**2
        extra = 2 if spec.heading_input else 0
        self.hidden = nn.Sequential(nn.Linear(flat + extra, spec.dense), nn.ReLU(inplace=True))
        self.classify = nn.Linear(spec.dense, spec.n_classes)

    def forward(self, image: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
        """Class logits (N, n_classes). ``heading``: (N, 2) = (cos θ_f, sin θ_f), if used."""
        z = torch.flatten(self.features(image), 1)
        if self.spec.heading_input:
            if heading is None:
                raise ValueError("this network takes the heading as a second input (N, 2)")
            z = torch.cat([z, heading], dim=1)
        return self.classify(self.hidden(z))


class ProbabilityHead(nn.Module):
    """Wraps :class:`PaperCnn` with the paper's softmax, for export."""

    def __init__(self, net: PaperCnn) -> None:
        super().__init__()
        self.net = net

    def forward(self, image: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
        """Class probabilities (N, n_classes), summing to 1."""
        return torch.softmax(self.net(image, heading), dim=1)


def parameter_count(net: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)
