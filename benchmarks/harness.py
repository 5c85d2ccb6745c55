"""Building and stepping nerfstudio pipelines in-process, the same way for our methods and for nerfacto."""

from __future__ import annotations

import copy
import os
import platform
import time
from pathlib import Path
from typing import Dict, Optional

import torch

from benchmarks.peers import configure_peer, is_peer


def machine_info() -> Dict[str, object]:
    """CPU model, cores, torch version: recorded with every benchmark row."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "gpu": gpu}


def method_config(method: str, data: Path, rays: Optional[int] = None):
    """A registered method's TrainerConfig pointed at ``data``, on the CPU.

    A copy of the registry's entry; nerfacto is set up as benchmarks.peers says (torch hash grid,
    single-process data manager), sampling rays inside the masks as nerfstudio does.
    """
    from nerfstudio.configs.method_configs import all_methods

    config = copy.deepcopy(all_methods[method])  # the registry is shared: never change its entry
    config.machine.device_type = "cpu"
    if is_peer(method):
        configure_peer(config, whole_images=False)
    config.pipeline.datamanager.data = Path(data)
    if rays is not None:
        config.pipeline.datamanager.train_num_rays_per_batch = rays
    return config


def build_pipeline(method: str, data: Path, rays: Optional[int] = None):
    """(config, pipeline in train mode) for ``method`` on ``data``."""
    config = method_config(method, data, rays)
    config.set_timestamp()
    pipeline = config.pipeline.setup(device="cpu", test_mode="val")
    pipeline.train()
    return config, pipeline


class StepRunner:
    """One optimiser step of a pipeline: losses, backward, Adam (as ns-train does, minus logging)."""

    def __init__(self, pipeline) -> None:
        self.pipeline = pipeline
        params = [p for p in pipeline.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(params, lr=1e-3, eps=1e-15)
        self.callbacks = []
        self.step_index = 0

    def __call__(self) -> float:
        start = time.perf_counter()
        self.optimizer.zero_grad(set_to_none=True)
        _, losses, _ = self.pipeline.get_train_loss_dict(step=self.step_index)
        sum(losses.values()).backward()
        self.optimizer.step()
        self.step_index += 1
        return time.perf_counter() - start
