"""One benchmark run in its own process: train a method for a wall-clock budget, evaluate, export, compare.

    python -m benchmarks.run_one --method tomato-nerf-fast --scene synth-tomato-128 --budget-s 600 --output X.jsonl

Appends one JSON line: method, preset flags, scene, budget, iterations done, rays/s, peak RSS, PSNR/SSIM/LPIPS
(per scale when multiscale), cloud accuracy against the true surface, the machine. A run that diverges is recorded
with ``"diverged": true``, not dropped.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.harness import machine_info
from benchmarks.scenes import get_scene


def _configure_peer(config) -> None:
    """nerfacto as a user would run it here: torch hash grid, offline LPIPS, whole images (not only masked rays)."""
    from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig
    from nerfstudio.data.pixel_samplers import PixelSamplerConfig

    from benchmarks.peers import offline_lpips_for_nerfstudio

    offline_lpips_for_nerfstudio()
    config.pipeline.model.implementation = "torch"
    config.mixed_precision = False
    old = config.pipeline.datamanager
    config.pipeline.datamanager = VanillaDataManagerConfig(
        data=old.data,
        dataparser=old.dataparser,
        train_num_rays_per_batch=old.train_num_rays_per_batch,
        eval_num_rays_per_batch=old.eval_num_rays_per_batch,
        pixel_sampler=PixelSamplerConfig(ignore_mask=True),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--method", required=True)
    parser.add_argument("--scene", required=True)
    parser.add_argument("--budget-s", type=float, required=True)
    parser.add_argument("--rays", type=int, default=None, help="rays per batch (default: the preset's)")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--export-points", type=int, default=100_000)
    parser.add_argument("--output", type=Path, required=True)
    parser.add_argument("--work-dir", type=Path, default=None)
    parser.add_argument("--set", nargs="*", default=[], help="model overrides key=value (python literals)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from tomato_nerf import workflow
    from tomato_nerf.trainer import TrainingDiverged

    scene = get_scene(args.scene)
    work = args.work_dir or Path(tempfile.mkdtemp(prefix=f"bench-{args.method}-"))
    config = workflow.method_trainer_config(args.method, scene.path, work / "runs", 10**9, args.budget_s, args.rays)
    if args.method.startswith("nerfacto"):
        _configure_peer(config)
    import ast

    overrides = {}
    for item in args.set:
        key, value = item.split("=", 1)
        overrides[key] = ast.literal_eval(value)
        setattr(config.pipeline.model, key, overrides[key])
    row = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "method": args.method,
        "overrides": overrides,
        "scene": args.scene,
        "budget_s": args.budget_s,
        "rays_per_batch": config.pipeline.datamanager.train_num_rays_per_batch,
        "load_average_at_start": os.getloadavg()[0],
        "machine": machine_info(),
        "diverged": False,
    }
    try:
        trained = workflow.train(config)
    except TrainingDiverged as error:
        row.update({"diverged": True, "error": str(error)})
        trained = None
    if trained is not None:
        row.update(
            {
                "iterations": trained.steps,
                "train_seconds": trained.seconds,
                "rays_per_s": trained.steps * row["rays_per_batch"] / trained.seconds,
                "peak_rss_mib": workflow.peak_rss_mib(),
            }
        )
        start = time.perf_counter()
        row["image_metrics"] = workflow.evaluate(trained.config_path)
        row["eval_seconds"] = time.perf_counter() - start
        if scene.truth is not None:
            start = time.perf_counter()
            cloud = workflow.export_point_cloud(trained.config_path, work / "export", args.export_points)
            from tomato_nerf.geometry import CompareOptions, compare_files

            options = CompareOptions(
                align="none", units="m", sor_neighbors=20, crop_min=scene.crop[0], crop_max=scene.crop[1]
            )
            result = compare_files(cloud, scene.truth, output_dir=work / "compare", options=options).to_dict()
            row["cloud_metrics"] = {
                "pred_to_truth_mm": result["pred_to_ref"],
                "truth_to_pred_mm": result["ref_to_pred"],
                "fscore": result["fscore"],
            }
            row["export_seconds"] = time.perf_counter() - start
        row["work_dir"] = str(work)
    row["peak_rss_mib"] = workflow.peak_rss_mib()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with open(args.output, "a") as out:
        out.write(json.dumps(row) + "\n")
    print(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
