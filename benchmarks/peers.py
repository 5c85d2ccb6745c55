"""Running nerfstudio's own nerfacto on a CPU, offline, for comparison runs only: the one compatibility module
of the benchmarks. It configures *copies* of a peer's TrainerConfig (``workflow.method_trainer_config`` deep-copies
the registry's entry), which then train through :func:`tomato_nerf.workflow.train` like ours; nerfstudio itself
(its method registry included) is not touched.

nerfacto as a user would run it on a CPU: torch hash grid (no tiny-cuda-nn), full precision, a single-process
data manager while training (data loading is not what is measured; ParallelDataManager's workers would only add
noise) with whole images (not only masked rays).

The saved run loads as any nerfacto run does: ``eval_setup`` (ns-eval, ns-export) sets the data manager's class
from ``all_methods["nerfacto"]`` (ParallelDataManager), not from config.yml, so the data manager's *config* stays
nerfacto's ParallelDataManagerConfig and only its ``_target`` names VanillaDataManager for the training. Loaded
for evaluation or export, it runs nerfstudio's one loader process, as ``ns-eval`` on any nerfacto run does; the
process start method is fixed to Linux's ``fork`` first (:func:`configure_peer`), because ParallelDataManager
otherwise makes it ``spawn`` for the whole process, and the evaluation's own DataLoader workers then fail.

nerfacto builds torchmetrics' own LPIPS in ``populate_modules``, as our models do: it works offline because
``python -m tomato_nerf.metrics.fetch_weights`` put the AlexNet weights in the project's cache folder at install
and :func:`configure_peer` points this process's torch hub there (``use_own_hub_dir``; a benchmark process loads
nothing else from torch hub), so nothing here patches torchmetrics and nothing is written into torch's shared cache.
"""

from __future__ import annotations

from nerfstudio.engine.trainer import TrainerConfig


def is_peer(method: str) -> bool:
    """Whether ``method`` is one of nerfstudio's own (configured by :func:`configure_peer`), not ours."""
    return method.startswith("nerfacto")


def configure_peer(config: TrainerConfig, whole_images: bool = True) -> None:
    """Set ``config`` (a TrainerConfig of nerfacto, already a copy) up for a CPU run, as the module says;
    ``whole_images=False`` keeps nerfstudio's default pixel sampler (rays inside the masks only). Also points this
    process's torch hub at the project's folder, where the LPIPS AlexNet the peer's ``populate_modules`` loads is."""
    from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManager
    from nerfstudio.data.datamanagers.parallel_datamanager import ParallelDataManagerConfig
    from nerfstudio.data.pixel_samplers import PixelSamplerConfig

    import multiprocessing

    from tomato_nerf.metrics.fetch_weights import use_own_hub_dir

    use_own_hub_dir()
    if multiprocessing.get_start_method(allow_none=True) is None:  # see the module docstring
        multiprocessing.set_start_method("fork")

    config.pipeline.model.implementation = "torch"
    # memory only (outputs are the same): 32768-ray eval chunks take ~8 GiB in nerfacto on a CPU
    config.pipeline.model.eval_num_rays_per_chunk = 1 << 13
    config.mixed_precision = False
    old = config.pipeline.datamanager
    config.pipeline.datamanager = ParallelDataManagerConfig(
        _target=VanillaDataManager,  # trains in this process; eval_setup gives it ParallelDataManager back
        data=old.data,
        dataparser=old.dataparser,
        train_num_rays_per_batch=old.train_num_rays_per_batch,
        eval_num_rays_per_batch=old.eval_num_rays_per_batch,
        pixel_sampler=PixelSamplerConfig(ignore_mask=whole_images),
    )
