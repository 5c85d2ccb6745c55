"""Running nerfstudio's own nerfacto on a CPU, offline, for comparison runs only: the one compatibility module
of the benchmarks. It configures copies of a peer's config; the only touch on nerfstudio itself is
:func:`peer_registered`, which lists such a copy in nerfstudio's method registry for the duration of a block
(``eval_setup`` reads the data manager class from there) and puts the original entry back after.

nerfacto as a user would run it on a CPU: torch hash grid (no tiny-cuda-nn), full precision, a single-process
VanillaDataManager (data loading is not what is measured; ParallelDataManager's workers would only add noise)
with whole images (not only masked rays).

nerfacto builds torchmetrics' own LPIPS in ``populate_modules``, as our models do: it works offline because
``python -m tomato_nerf.metrics.fetch_weights`` put the AlexNet weights in the project's cache folder at install
and :func:`configure_peer` points this process's torch hub there (``use_own_hub_dir``; a benchmark process loads
nothing else from torch hub), so nothing here patches torchmetrics and nothing is written into torch's shared cache.
"""

from __future__ import annotations

import contextlib
import copy
from typing import Iterator


def is_peer(method: str) -> bool:
    """Whether ``method`` is one of nerfstudio's own (configured by :func:`configure_peer`), not ours."""
    return method.startswith("nerfacto")


def configure_peer(config, whole_images: bool = True) -> None:
    """Set ``config`` (a TrainerConfig of nerfacto, already a copy) up for a CPU run, as the module says;
    ``whole_images=False`` keeps nerfstudio's default pixel sampler (rays inside the masks only). Also points this
    process's torch hub at the project's folder, where the LPIPS AlexNet the peer's ``populate_modules`` loads is."""
    from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig
    from nerfstudio.data.pixel_samplers import PixelSamplerConfig

    from tomato_nerf.metrics.fetch_weights import use_own_hub_dir

    use_own_hub_dir()

    config.pipeline.model.implementation = "torch"
    # memory only (outputs are the same): 32768-ray eval chunks take ~8 GiB in nerfacto on a CPU
    config.pipeline.model.eval_num_rays_per_chunk = 1 << 13
    config.mixed_precision = False
    old = config.pipeline.datamanager
    config.pipeline.datamanager = VanillaDataManagerConfig(
        data=old.data,
        dataparser=old.dataparser,
        train_num_rays_per_batch=old.train_num_rays_per_batch,
        eval_num_rays_per_batch=old.eval_num_rays_per_batch,
        pixel_sampler=PixelSamplerConfig(ignore_mask=whole_images),
    )


@contextlib.contextmanager
def peer_registered(method: str) -> Iterator[None]:
    """Within the block, nerfstudio's registry lists a configured *copy* of ``method``; the original entry is
    put back after.

    ``eval_setup`` (ns-eval, ns-export) takes the data manager class from ``all_methods[config.method_name]``,
    not from the saved config, so a kept nerfacto model must be loaded while the entry names the
    single-process data manager it was trained with.
    """
    from nerfstudio.configs.method_configs import all_methods

    original = all_methods[method]
    configured = copy.deepcopy(original)
    configure_peer(configured)
    all_methods[method] = configured
    try:
        yield
    finally:
        all_methods[method] = original
