"""Views in which something close to the camera fills the frame: a neighbouring plant walked past, a leaf on the lens.

Such a view holds few of the SfM points the others see: what fills it is too near for the views beside it to
match, and it hides the plant and the room behind. With n_i the 3-D points view i observes and m their median
over the registered views, view i is *blocked* when

    n_i < min_point_share * m.

Blocked views are dropped from the scene (a mask cannot hold the plant where the plant is hidden, and training
on them puts floaters in front of the camera) as long as the scene keeps ``min_kept_share`` of the frames given
to SfM; otherwise the capture is refused, with the frames named: process-data never loses more than that share
of a capture without saying no.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List

import numpy as np

from tomato_nerf.errors import InputError


@dataclass(frozen=True)
class BlockedViewOptions:
    """When a registered view is blocked, and how many may be dropped."""

    min_point_share: float = 0.3
    """A view observing fewer 3-D points than this share of the median view is blocked (0: never). The other views
    of the capture-condition sweep observe at least 0.36 of the median (the lower loop of a two-loop capture), the
    views looking through a neighbour's canopy 0.09-0.29 (benchmarks/results/notes.md)."""
    min_kept_share: float = 0.9
    """Dropping the blocked views must leave this share of the frames given to SfM registered, or the capture is
    refused."""


def observed_points(reconstruction: Any) -> Dict[str, int]:
    """{image name: 3-D points it observes} over the registered images of a pycolmap model."""
    return {image.name: int(image.num_points3D) for image in reconstruction.images.values() if image.has_pose}


def blocked_views(reconstruction: Any, options: BlockedViewOptions = BlockedViewOptions()) -> Dict[str, float]:
    """{image name: its 3-D points over the median view's} of the blocked views (module docstring)."""
    return _blocked(observed_points(reconstruction), options)


def _blocked(counts: Dict[str, int], options: BlockedViewOptions) -> Dict[str, float]:
    """:func:`blocked_views` of the per-view 3-D point ``counts`` (:func:`observed_points`)."""
    return below_median(counts, options.min_point_share)


def below_median(values: Dict[str, float], share: float) -> Dict[str, float]:
    """{view: value / median} of the views whose value is below ``share`` x the median over >= 3 views (none when
    ``share`` <= 0 or the median is not positive)."""
    if len(values) < 3 or share <= 0:
        return {}
    median = float(np.median(list(values.values())))
    if median <= 0:
        return {}
    return {name: value / median for name, value in sorted(values.items()) if value < share * median}


def drop_views(reconstruction: Any, names: List[str]) -> None:
    """Deregister the frames of the images called ``names`` (their observations leave the points' tracks)."""
    by_name = {image.name: image for image in reconstruction.images.values()}
    for name in names:
        reconstruction.deregister_frame(by_name[name].frame_id)


class BlockedCapture(InputError):
    """Too many views are blocked to drop them."""


def views_to_drop(reconstruction: Any, given: int, options: BlockedViewOptions = BlockedViewOptions()) -> Dict[str, float]:
    """The blocked views (:func:`blocked_views`) when the model keeps ``options.min_kept_share`` of the ``given``
    frames without them; raises :class:`BlockedCapture` naming them otherwise."""
    counts = observed_points(reconstruction)
    blocked = _blocked(counts, options)
    low, high = (f"{100 * share:.0f}" for share in (min(blocked.values(), default=0), max(blocked.values(), default=0)))
    refuse_unless_kept(
        blocked, len(counts), given, options,
        f"see {low if low == high else f'{low}-{high}'} % of the SfM points of the median view: something close to "
        "the camera fills them (a neighbouring plant walked past, a leaf on the lens)",
    )
    return blocked


def refuse_unless_kept(dropped: Dict[str, float], registered: int, given: int, options: BlockedViewOptions,
                       why: str) -> None:
    """Raise :class:`BlockedCapture` when leaving out the views ``dropped`` (``why``: what is wrong with them)
    would leave fewer than ``options.min_kept_share`` of the ``given`` frames among the ``registered`` ones."""
    if dropped and registered - len(dropped) < options.min_kept_share * given:
        raise BlockedCapture(
            f"{len(dropped)} of {given} views ({', '.join(dropped)}) {why}; without them "
            f"{registered - len(dropped)} of the {given} frames would have poses",
            fix="film farther from the neighbouring plants, or delete those frames and run again",
        )
