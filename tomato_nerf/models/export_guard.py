"""Stop ``ns-export pointcloud`` on a model whose plant box holds (almost) nothing, instead of drawing rays forever.

nerfstudio 1.1.5's exporter (``exporter_utils.generate_point_cloud``) draws batches of training rays until
``num_points`` rays have passed its filters: opacity (the alpha of ``model.get_rgba_image``) > 0.5, then the
optional ``--obb-*`` crop box. It has no other way out: on a model that learnt almost nothing inside the plant box
(wrong masks, a training that failed) almost no ray passes and it keeps "collecting points" for hours.

Our model's ``get_rgba_image`` is the one call of that loop that sees every batch's alpha, so it hands the alpha
to :func:`check_point_cloud_export`. That reads the loop's own state (``num_points``, asked; ``points``, the
accepted points of the earlier batches, crop included) from its frame, so nothing is kept between batches or
exports, and raises :class:`~tomato_nerf.errors.InputError` once at least :data:`MIN_RAYS` rays were drawn and
fewer than :data:`MIN_ACCEPTED_FRACTION` of them gave a point. Called by anything but that loop (the renderers,
a test) it does nothing. ``get_rgba_image`` is a :func:`~tomato_nerf.errors.nerfstudio_boundary`: under
``ns-export pointcloud`` / ``poisson`` (or ``ExportPointCloud.main`` in-process, as ``workflow.export_point_cloud``
runs it) the error is one ``error:`` line on stderr and exit status 2; a Python caller of ``generate_point_cloud``
gets the InputError.

The rule bounds every export: one that passes it has at least 1 point per 100 rays, so it ends within
max(:data:`MIN_RAYS`, 100 x ``num_points``) rays plus a batch; one that fails is refused after :data:`MIN_RAYS`
rays (rounded up to a batch: one at ns-export's default 32768 rays per batch). A model trained briefly on right
masks gives far more: 9 % of the export rays on the suite's 32 px plant after 120 steps (a perfect one: its mask
fraction in the box, 15 %); the same scene's masks cut to a 2 x 2 px speck, 10 or 200 steps: 0 of 32768 / 131072
(before this check, ns-export on the 200-step run was still collecting points after 4 minutes). In between: after
20-40 steps of 512 rays on right masks the silhouette term has emptied the box before the plant grows in it
(0.4 %), and such an export is refused too.
"""

from __future__ import annotations

import sys
from types import FrameType
from typing import Optional

from torch import Tensor

from tomato_nerf.errors import InputError

MIN_RAYS = 1 << 14
"""Rays drawn before the rule judges: one batch of ``workflow.export_point_cloud``'s, half of ns-export's default
(a 1.5 % model gives 246 +- 16 points in 16384 rays, 5 sigma above the 164 it needs: never refused by chance)."""
MIN_ACCEPTED_FRACTION = 0.01
"""A model giving fewer points per ray than this has a nearly empty plant box (see the module docstring)."""
OPACITY_THRESHOLD = 0.5
"""nerfstudio 1.1.5's own filter in generate_point_cloud: ``rgba[..., -1] > 0.5``."""
_EXPORTER = ("nerfstudio.exporter.exporter_utils", "generate_point_cloud")


def _exporter_frame(frame: Optional[FrameType], depth: int = 4) -> Optional[FrameType]:
    """The frame of nerfstudio's point-cloud loop among the ``depth`` callers above ``frame`` (None: not called by it)."""
    for _ in range(depth):
        if frame is None:
            return None
        if (frame.f_globals.get("__name__"), frame.f_code.co_name) == _EXPORTER:
            return frame
        frame = frame.f_back
    return None


def too_few_points(accepted: int, asked: int, rays: int) -> bool:
    """The rule: the loop has not got its points yet, has drawn at least :data:`MIN_RAYS` rays, and fewer than
    :data:`MIN_ACCEPTED_FRACTION` of them gave a point."""
    return accepted < asked and rays >= MIN_RAYS and accepted < MIN_ACCEPTED_FRACTION * rays


def check_point_cloud_export(alpha: Tensor) -> None:
    """Called with each batch's alpha [N]; raises InputError when generate_point_cloud would not end (above)."""
    frame = _exporter_frame(sys._getframe(1))
    if frame is None:
        return
    state = frame.f_locals
    asked, earlier, cropped = state.get("num_points"), state.get("points"), state.get("crop_obb") is not None
    del frame, state
    if not isinstance(asked, int) or not isinstance(earlier, list):
        return  # not the loop this was written for: leave it alone
    batch_rays = alpha.numel()
    rays = batch_rays * (len(earlier) + 1)  # the exporter's batches all hold num_rays_per_batch rays
    accepted = sum(int(points.shape[0]) for points in earlier) + int((alpha > OPACITY_THRESHOLD).sum())
    if not too_few_points(accepted, asked, rays):
        return
    where = "the --obb crop box holds almost none of the plant" if cropped else "the plant box is nearly empty"
    raise InputError(
        f"the model holds too few plant points: {accepted} of the {asked} asked after {rays} rays "
        f"({accepted / rays:.2%} of them reach opacity {OPACITY_THRESHOLD}, at least {MIN_ACCEPTED_FRACTION:.0%} needed: "
        f"{where}; stopped rather than draw rays without end)",
        fix="check the masks (process_data.json's summary.mask_checks: white on the plant) and that the training learnt "
        "the plant (its plant PSNR, the viewer), then train again",
    )
