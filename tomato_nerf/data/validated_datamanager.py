"""nerfstudio's VanillaDataManager behind :func:`tomato_nerf.validation.validate_scene` (used by tiny-nerf).

A broken nerfstudio-data scene then stops ``ns-train`` with one line naming the file and the problem,
before nerfstudio's dataparser meets it. In ``inference`` mode (ns-export, ns-viewer) nerfstudio does not
open the images, so only transforms.json itself is checked there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Type, Union

import torch

from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManager, VanillaDataManagerConfig
from nerfstudio.data.datasets.base_dataset import InputDataset

from tomato_nerf.validation import reads_nerfstudio_data, validate_scene


@dataclass
class ValidatedDataManagerConfig(VanillaDataManagerConfig):
    """VanillaDataManagerConfig whose data manager checks the scene first."""

    _target: Type = field(default_factory=lambda: ValidatedDataManager)


class ValidatedDataManager(VanillaDataManager[InputDataset]):
    """VanillaDataManager that validates a nerfstudio-data scene before parsing it."""

    def __init__(
        self,
        config: ValidatedDataManagerConfig,
        device: Union[torch.device, str] = "cpu",
        test_mode: Literal["test", "val", "inference"] = "val",
        world_size: int = 1,
        local_rank: int = 0,
        **kwargs,
    ):
        if reads_nerfstudio_data(config.dataparser):
            split = "test" if test_mode in ("test", "inference") else "val"
            data = config.data if config.data is not None else config.dataparser.data
            validate_scene(data, splits=("train", split), check_files=test_mode != "inference")
        super().__init__(config, device=device, test_mode=test_mode, world_size=world_size, local_rank=local_rank, **kwargs)
