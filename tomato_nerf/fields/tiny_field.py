"""The tiny NeRF field of the citrus study (section 3.2): positional encoding -> one MLP -> (sigma, rgb).

No view direction input: colour depends on position only.
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from jaxtyping import Float
from torch import Tensor, nn

from nerfstudio.cameras.rays import RaySamples
from nerfstudio.data.scene_box import SceneBox
from nerfstudio.field_components.encodings import NeRFEncoding
from nerfstudio.field_components.field_heads import FieldHeadNames
from nerfstudio.field_components.mlp import MLP
from nerfstudio.fields.base_field import Field

from tomato_nerf.field_components.hash_encoding import check_finite_positions


class TinyNeRFField(Field):
    """sigma(x), c(x) = heads(MLP(gamma(x))), gamma the sin/cos encoding of the citrus study's eq. (1).

    Positions are mapped into the scene box as u in [-1, 1]^3; nerfstudio's NeRFEncoding computes
    sin(2 pi 2^k v), so feeding v = u / 2 gives exactly eq. (1): sin(2^k pi u), k = 0 .. L-1.

    Args:
        aabb: scene box the positions are normalised by.
        num_frequencies: L, the number of frequency bands per axis.
        num_layers: D, hidden layers of the MLP.
        layer_width: W, channels per hidden layer.
        skip_connections: layers that get the encoded input concatenated again (NeRF uses layer 4).
        density_activation: softplus (smooth, never "dead") or ReLU as in NeRF.
    """

    def __init__(
        self,
        aabb: Float[Tensor, "2 3"],
        num_frequencies: int = 6,
        num_layers: int = 8,
        layer_width: int = 256,
        skip_connections: Tuple[int, ...] = (4,),
        density_activation: str = "softplus",
    ) -> None:
        super().__init__()
        self.register_buffer("aabb", aabb.clone())
        self.position_encoding = NeRFEncoding(
            in_dim=3,
            num_frequencies=num_frequencies,
            min_freq_exp=0.0,
            max_freq_exp=float(num_frequencies - 1),
            include_input=True,
        )
        skips = tuple(s for s in skip_connections if 0 < s < num_layers)
        self.mlp = MLP(
            in_dim=self.position_encoding.get_out_dim(),
            num_layers=num_layers,
            layer_width=layer_width,
            skip_connections=skips or None,
            activation=nn.ReLU(),
            out_activation=nn.ReLU(),
        )
        self.density_head = nn.Linear(layer_width, 1)
        self.rgb_head = nn.Linear(layer_width, 3)
        self.density_activation = nn.Softplus() if density_activation == "softplus" else nn.ReLU()

    def encode(self, positions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs enc"]:
        check_finite_positions(positions, "TinyNeRFField")
        unit = SceneBox.get_normalized_positions(positions, self.aabb) * 2.0 - 1.0
        return self.position_encoding(unit * 0.5)

    def get_density(self, ray_samples: RaySamples) -> Tuple[Float[Tensor, "*bs 1"], Float[Tensor, "*bs W"]]:
        features = self.mlp(self.encode(ray_samples.frustums.get_positions()))
        return self.density_activation(self.density_head(features)), features

    def get_outputs(
        self, ray_samples: RaySamples, density_embedding: Optional[Tensor] = None
    ) -> Dict[FieldHeadNames, Tensor]:
        assert density_embedding is not None
        return {FieldHeadNames.RGB: torch.sigmoid(self.rgb_head(density_embedding))}
