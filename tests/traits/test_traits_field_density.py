"""`scene_density`: a trained field's sigma at scene points, per scene unit, against a field known in closed form.

nerfstudio's dataparser maps scene points by ``p = s (R p_scene + t)``. A ball of density sigma and radius r in the
model's frame is, in the scene's, a ball of radius r / s at ``R^T (c / s - t)`` with density ``s sigma`` per scene
unit, and the optical depth through its middle, ``2 r sigma``, is the same in both frames.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tomato_nerf.errors import InputError
from tomato_nerf.traits.field_density import scene_density
from tomato_nerf.traits.frame import rotation_to_z

CENTRE, RADIUS, SIGMA = np.array([0.1, -0.2, 0.05]), 0.3, 50.0  # the ball, in the model's frame
ROTATION = rotation_to_z(np.array([0.3, -0.5, 0.8]))  # not symmetric: R and R^T differ
OFFSET, SCALE = np.array([0.3, -0.1, 0.2]), 0.25


def _run(folder: Path, monkeypatch, with_density: bool = True) -> tuple[Path, list]:
    """A run folder whose 'trained model' is the ball (nerfstudio's eval_setup replaced by one that returns it), and
    the list of what eval_setup was asked to load."""
    import torch
    from nerfstudio.utils import eval_utils

    class BallField(torch.nn.Module):
        def density_at(self, positions: torch.Tensor) -> torch.Tensor:
            inside = torch.linalg.norm(positions - torch.as_tensor(CENTRE, dtype=positions.dtype), dim=-1) < RADIUS
            return (inside.to(positions.dtype) * SIGMA)[..., None]

    class Model(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.field = BallField() if with_density else torch.nn.Identity()
            self.weight = torch.nn.Parameter(torch.zeros(1))

    class Pipeline:
        model = Model()

    loaded = []

    def eval_setup(config, test_mode="test"):
        loaded.append((Path(config), test_mode))
        return None, Pipeline(), None, None

    monkeypatch.setattr(eval_utils, "eval_setup", eval_setup)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yml").write_text("method_name: test\n")
    transform = np.concatenate([ROTATION, OFFSET[:, None]], axis=1)
    (folder / "dataparser_transforms.json").write_text(json.dumps({"transform": transform.tolist(), "scale": SCALE}))
    return folder, loaded


def test_the_density_is_the_fields_per_scene_unit_at_the_mapped_point(tmp_path, monkeypatch):
    run, loaded = _run(tmp_path, monkeypatch)
    density = scene_density(run)
    assert loaded == [(tmp_path / "config.yml", "inference")]
    centre = ROTATION.T @ (CENTRE / SCALE - OFFSET)  # the ball in the scene's frame
    radius = RADIUS / SCALE
    rng = np.random.default_rng(0)
    unit = rng.normal(size=(500, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    inside, outside = centre + 0.95 * radius * unit, centre + 1.05 * radius * unit
    np.testing.assert_allclose(density(np.concatenate([centre[None], inside])), SCALE * SIGMA)
    np.testing.assert_array_equal(density(outside), 0.0)
    # the optical depth through the middle is the model's, 2 r sigma, in any frame
    line = centre + np.linspace(-1.5 * radius, 1.5 * radius, 6001)[:, None] * unit[0]
    values = density(line)
    depth = float(np.sum(0.5 * (values[1:] + values[:-1]))) * 3 * radius / 6000  # trapezoids
    assert depth == pytest.approx(2 * RADIUS * SIGMA, rel=2e-3)


def test_every_chunk_is_filled_in_order(tmp_path, monkeypatch):
    """Points taken 777 at a time (the last chunk partial) give what one pass gives."""
    run, _ = _run(tmp_path, monkeypatch)
    centre = ROTATION.T @ (CENTRE / SCALE - OFFSET)
    points = centre + np.random.default_rng(1).uniform(-1.5, 1.5, size=(2500, 3)) * RADIUS / SCALE
    whole = scene_density(run)(points)
    assert 0 < (whole > 0).sum() < len(points)  # both sides of the skin
    np.testing.assert_array_equal(scene_density(run, chunk=777)(points), whole)


def test_a_field_without_density_at_gives_none_and_a_folder_without_config_an_input_error(tmp_path, monkeypatch):
    assert scene_density(_run(tmp_path / "run", monkeypatch, with_density=False)[0]) is None
    with pytest.raises(InputError, match="config.yml"):
        scene_density(tmp_path / "nothing")
