"""Tomato-NeRF's settings: every field of :class:`~tomato_nerf.models.tomato_nerf.TomatoNeRFModelConfig` but its
``_target``. Apart from the model, so that what the model is built from (:mod:`.active_parts`) reads them
without importing the model; the presets in method_configs.py differ only in these values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Literal, Optional, Tuple

from nerfstudio.models.base_model import ModelConfig

from tomato_nerf.model_components.background_volume import BackgroundVolumeConfig


@dataclass
class TomatoNeRFSettings(ModelConfig):
    """The hash grid, sampler, losses and background of Tomato-NeRF (paper section III)."""

    implementation: Literal["auto", "tcnn", "torch"] = "auto"
    """Hash grid / MLP backend: auto = tcnn with tiny-cuda-nn on CUDA, our CPU hash grid otherwise."""
    bounds: Literal["auto", "plant-box", "unbounded"] = "auto"
    """What the field covers. auto: the scene model's plant box when the scene has masks (or alpha), else the
    whole scene under scene contraction."""
    # hash grid (paper III.A: T, F, L)
    num_levels: int = 12
    """L: number of hash-grid levels."""
    features_per_level: int = 2
    """F: features per level."""
    log2_hashmap_size: int = 17
    """log2 of T, the per-level table size."""
    min_res: int = 16
    """Coarsest grid resolution."""
    max_res: Optional[int] = None
    """Finest grid resolution; None = from the pixel footprint: box size / footprint (no cell finer than a pixel)."""
    max_res_cap: int = 2048
    """Upper bound on the automatic max_res."""
    hidden_dim: int = 64
    """Width of the density MLP."""
    geo_feat_dim: int = 15
    """Features passed from the density MLP to the colour MLP."""
    hidden_dim_color: int = 64
    """Width of the colour MLP."""
    num_layers_color: int = 2
    """Layers of the colour MLP."""
    sh_levels: int = 4
    """Spherical-harmonics levels of the view-direction encoding."""
    footprint_attenuation: bool = True
    """Fade hash levels finer than a sample's pixel footprint (Zip-NeRF), so coarse views do not blur fine ones."""
    # proposal sampler (paper III.B)
    num_proposal_samples_per_ray: Tuple[int, ...] = (64,)
    """Samples per ray for each proposal network (one entry per network)."""
    num_nerf_samples_per_ray: int = 24
    """Samples per ray of the plant field."""
    proposal_net_args_list: List[Dict] = field(
        default_factory=lambda: [
            # res <= 96 with T = 2^20: every level is dense (grid_sample), 7x faster than hashing on a CPU
            {"num_levels": 5, "max_res": 96, "log2_hashmap_size": 20, "hidden_dim": 16},
            {"num_levels": 5, "max_res": 96, "log2_hashmap_size": 20, "hidden_dim": 16},
        ]
    )
    """Arguments of each proposal density field (the last entry is reused when there are more networks)."""
    proposal_update_every: int = 5
    """Update the proposal networks' sampling schedule every n steps (after warm-up)."""
    proposal_warmup: int = 500
    """Steps over which that n grows from 1."""
    use_proposal_weight_anneal: bool = True
    """Anneal the proposal weights before PDF sampling (Mip-NeRF 360 eq. 18)."""
    proposal_weights_anneal_max_num_iters: int = 500
    """Steps of that annealing."""
    proposal_weights_anneal_slope: float = 10.0
    """Slope of that annealing."""
    near_plane: float = 0.05
    """Nearest sample distance from a camera."""
    far_plane: float = 1000.0
    """Farthest sample distance (unbounded scenes)."""
    # losses (paper III.C), each logged separately
    rgb_loss_mult: float = 1.0
    """Eq. (2): pixel-area-weighted MSE."""
    silhouette_loss_mult: float = 0.01
    """Eq. (3), as a BCE between accumulation and plant mask (see losses.silhouette_loss for why not the MSE)."""
    density_loss_mult: float = 0.001
    """Eq. (4): proposal density vs. field density on the final samples."""
    smoothness_loss_mult: float = 1e-5
    """Eq. (5): mean |grad log(1 + sigma)| by finite differences."""
    smoothness_num_points: int = 1024
    """Samples per step the smoothness term is evaluated on (4 density queries each)."""
    interlevel_loss_mult: float = 1.0
    """Proposal networks' interlevel loss (Mip-NeRF 360)."""
    distortion_loss_mult: float = 0.0
    """Mip-NeRF 360 distortion loss on the field's weights (the usual remedy for floaters). Off: on fern (no masks,
    scene contraction) it cost 0.5 dB at 150 s (17.7 vs 18.2 dB, benchmarks/results/fern_distortion.jsonl), and with
    a plant box the silhouette term already empties the air around the plant."""
    depth_loss_mult: float = 0.01
    """Expected depth vs. SfM point depth on the pixels SfM points land on (needs batch['sfm_depth'])."""
    background_model: Literal["auto", "direction", "volume"] = "auto"
    """Background of a masked scene. auto: the scene model's choice (volume when the background shows parallax);
    direction: colour by ray direction only (a background at infinity); volume: a contracted 3D field."""
    background_volume: BackgroundVolumeConfig = field(default_factory=BackgroundVolumeConfig)
    """The 3D background's size (used when background_model resolves to volume)."""
    background_color: Literal["random", "last_sample", "black", "white"] = "random"
    """Background behind the samples when there is no background field (RGBA scenes train with random)."""
    predict_normals: bool = True
    """Output normals (-grad sigma) when rendering for eval/export (never in training: it costs a backward)."""
    surface_depth_fraction: float = 0.25
    """The ``depth`` output (ns-export's points, the viewer's depth) is the distance at which a ray's accumulated
    weight reaches this (:func:`~tomato_nerf.model_components.rendering.depth_at_fraction`; nerfstudio's median
    depth is 0.5). A trained surface is a soft ramp of density: at 0.5 the points sat 2-3 mm inside the fruit, all
    diameters too small. Chosen on the tuning plant (``python -m benchmarks.depth_fraction``, tomato seed 31):
    0.5 / 0.35 / 0.25 gave fruit diameter errors 13.9 / 9.8 / 6.2 % (equatorial), height 2.0 / 1.0 / 0.9 %,
    cloud -> truth 6.26 / 5.69 / 5.76 mm; 0.15, tried on a traits-block plant, added 3 false fruit. (Those were
    sample midpoints; the depth is now exact within the sample, which moved the tuning cherry's fruit points by
    0.03 mm in the median at 16 field samples a ray. Fruit sizes come from the field, traits.field_probe.)"""
    normals_min_accumulation: float = 0.1
    """Normals only on rays whose plant opacity reaches this (others get a zero normal, grey in the viewer): the
    backward through the hash grid is the costliest part of a render, and ns-export keeps rays above 0.5 only."""
