"""The one log line that says which parts of Tomato-NeRF a scene switched on, and why."""

from __future__ import annotations

from typing import Dict, Optional, Protocol

from nerfstudio.model_components.renderers import RGBRenderer

from tomato_nerf.data.scene_model import SceneModel
from tomato_nerf.fields.background_field import DirectionalBackgroundField
from tomato_nerf.model_components.background_volume import BackgroundVolume
from tomato_nerf.models.tomato_nerf_settings import TomatoNeRFSettings

LOSS_NEEDS = {"silhouette": "needs plant masks", "sparse_depth": "needs SfM depth"}


class BuiltModel(Protocol):
    """What is read off a built :class:`~tomato_nerf.models.tomato_nerf.TomatoNeRFModel`."""

    @property
    def config(self) -> TomatoNeRFSettings: ...

    scene_model: Optional[SceneModel]
    background_volume: Optional[BackgroundVolume]
    background_field: Optional[DirectionalBackgroundField]
    has_alpha: bool
    renderer_rgb: RGBRenderer
    uses_plant_box: bool
    finest_resolution: int

    @property
    def active_losses(self) -> Dict[str, bool]: ...


def background_description(model: BuiltModel) -> str:
    """What holds the background and the reason: the scene model's test, or the background_model flag."""
    choice = model.config.background_model
    reason = model.scene_model.background_reason if model.scene_model is not None else "no scene model"
    if model.background_volume is not None:
        how = "forced by background_model" if choice == "volume" else reason
        return f"3D contracted field around the plant box + direction-only beyond ({how})"
    if model.background_field is not None:
        how = "forced by background_model" if choice == "direction" else reason
        return f"direction-only field ({how})"
    return "random colours (RGBA images)" if model.has_alpha else model.renderer_rgb.background_color


def describe_active_parts(model: BuiltModel, implementation: str) -> str:
    """Scene model, background, hash grid, samples and every loss term on / off (with why when off)."""
    config = model.config
    box_reason = model.scene_model.plant_box_source if model.scene_model is not None else "no scene model"
    lines = [
        f"scene model: {'plant box' if model.uses_plant_box else 'unbounded (scene contraction)'} ({box_reason})",
        f"background: {background_description(model)}",
        f"hash grid: L={config.num_levels} F={config.features_per_level} T=2^{config.log2_hashmap_size} "
        f"res {config.min_res}..{model.finest_resolution} "
        f"({implementation}{', footprint-attenuated' if config.footprint_attenuation else ''})",
        f"samples/ray: proposals {tuple(config.num_proposal_samples_per_ray)}, field {config.num_nerf_samples_per_ray}",
    ]
    for name, on in model.active_losses.items():
        lines.append(f"loss {name}: {'on' if on else 'off'}" + ("" if on else f" ({LOSS_NEEDS.get(name, 'multiplier is 0')})"))
    return "[bold green]Tomato-NeRF[/bold green] " + "; ".join(lines)
