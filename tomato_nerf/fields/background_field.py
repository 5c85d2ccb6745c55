"""The background of a masked scene: far away, so its colour depends on the ray direction only.

c_bg(d) = sigmoid(MLP(H((d + 1) / 2))), H a small hash grid over the unit direction (a texture on the
sky sphere). It is evaluated once per ray, not per sample, so it is nearly free, yet sharp enough for a
textured greenhouse behind the plant; it replaces an unbounded contracted field when plant masks say
where the plant is (paper: "model only what a scene requires").
"""

from __future__ import annotations

from jaxtyping import Float
from torch import Tensor, nn

from nerfstudio.field_components.mlp import MLP
from nerfstudio.fields.base_field import get_normalized_directions

from tomato_nerf.field_components.hash_encoding import CPUHashEncoding


class DirectionalBackgroundField(nn.Module):
    """Direction-only background colour, c_bg(d) (see module docstring)."""

    def __init__(
        self, num_levels: int = 8, max_res: int = 512, log2_hashmap_size: int = 17, hidden_dim: int = 32
    ) -> None:
        super().__init__()
        self.encoding = CPUHashEncoding(num_levels, 8, max_res, log2_hashmap_size, features_per_level=2)
        self.mlp = MLP(
            in_dim=self.encoding.get_out_dim(),
            num_layers=1,
            layer_width=hidden_dim,
            out_dim=3,
            activation=nn.ReLU(),
            out_activation=nn.Sigmoid(),
        )

    def forward(self, directions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs 3"]:
        unit = get_normalized_directions(directions).reshape(-1, 3)
        return self.mlp(self.encoding(unit)).reshape(*directions.shape[:-1], 3).to(directions)
