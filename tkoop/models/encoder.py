"""The residual network of Appendix E.3 used by every learned model.

Blocks are {Linear}-{ReLU}-{Linear}-{Residual}-{ReLU} (He et al. 2015):

.. math::

    h \\leftarrow \\mathrm{ReLU}(h + W_2 \\, \\mathrm{ReLU}(W_1 h + b_1) + b_2)

between an input layer Linear(in, hidden) and an output layer Linear(hidden, out), both
without activation, as in the authors' ``ResidualNetwork`` (script/utils/network.py).
Table 5: hidden 256 and 3 blocks (NNDM: 512 on some suites).
"""

from __future__ import annotations

import torch
from torch import nn


class ResidualBlock(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(width, width), nn.Linear(width, width)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.relu(h + self.fc2(torch.relu(self.fc1(h))))


class ResidualNetwork(nn.Module):
    """in_dim -> out_dim through ``blocks`` residual blocks of width ``hidden``."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 256, blocks: int = 3) -> None:
        super().__init__()
        self.initial = nn.Linear(in_dim, hidden)
        self.blocks = nn.Sequential(*[ResidualBlock(hidden) for _ in range(blocks)])
        self.final = nn.Linear(hidden, out_dim)
        self.in_dim, self.out_dim, self.hidden, self.num_blocks = in_dim, out_dim, hidden, blocks

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.final(self.blocks(self.initial(x)))
