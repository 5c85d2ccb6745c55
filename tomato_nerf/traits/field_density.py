"""A trained run's density at points of its scene's frame (the frame of ns-export --save-world-frame's clouds).

nerfstudio's dataparser maps scene points to the model's frame by ``p = s (R p_scene + t)``
(``dataparser_transforms.json``); a length ``ds`` in the scene is ``s ds`` there, so the optical depth per scene
unit is ``s sigma(p)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError
from tomato_nerf.traits.sources import dataparser_transform

SceneDensity = Callable[[Float[np.ndarray, "n 3"]], Float[np.ndarray, " n"]]


def scene_density(run_dir: Path, chunk: int = 65536) -> Optional[SceneDensity]:
    """sigma per scene unit from the plant field of the run in ``run_dir`` (the folder of its config.yml), or None
    when its model has no ``density_at`` (tiny-nerf, nerfacto: their fields take rays, not bare points). The field
    is queried ``chunk`` points at a time."""
    import torch
    from nerfstudio.utils.eval_utils import eval_setup

    config = Path(run_dir) / "config.yml"
    if not config.is_file():
        raise InputError("holds no config.yml", path=run_dir, fix="give the run folder (the folder of its config.yml)")
    rotation, offset, scale = dataparser_transform(run_dir)
    try:
        _, pipeline, _, _ = eval_setup(config, test_mode="inference")
    except (Exception, SystemExit) as error:  # a moved class, a missing checkpoint: said in one line
        raise InputError(f"cannot load the trained model ({type(error).__name__}: {str(error)[:120]})", path=config,
                         fix="give the run's exported cloud instead, or --no-field-sizes") from None
    field = getattr(pipeline.model, "field", None)
    if not hasattr(field, "density_at"):
        return None
    device = next(pipeline.model.parameters()).device

    def density(points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
        model_points = scale * (np.asarray(points, dtype=np.float64) @ rotation.T + offset)
        out = np.empty(len(model_points))
        with torch.no_grad():
            for start in range(0, len(model_points), chunk):
                batch = torch.as_tensor(model_points[start:start + chunk], dtype=torch.float32, device=device)
                out[start:start + chunk] = field.density_at(batch)[..., 0].double().cpu().numpy()
        return scale * out

    return density
