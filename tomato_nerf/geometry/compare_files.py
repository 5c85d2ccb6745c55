"""Comparing two point-cloud files: read both, :func:`~tomato_nerf.geometry.compare.compare_clouds`, write the report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

from tomato_nerf.geometry.compare import CompareOptions, ComparisonResult, ProgressCallback, compare_clouds
from tomato_nerf.geometry.io import read_points
from tomato_nerf.geometry.outputs import write_report


def compare_files(
    pred_path: Union[str, Path],
    ref_path: Union[str, Path],
    output_dir: Optional[Union[str, Path]] = None,
    options: Optional[CompareOptions] = None,
    progress: Optional[ProgressCallback] = None,
) -> ComparisonResult:
    """Read both files, compare them and (if ``output_dir``) write the report files there atomically."""
    options = options or CompareOptions()
    options.check()
    step = progress or (lambda _message: None)
    step("reading point clouds")
    pred = read_points(pred_path, "prediction")
    ref = read_points(ref_path, "reference")
    result = compare_clouds(pred, ref, options, progress=progress, pred_path=pred_path, ref_path=ref_path)
    if output_dir is not None:
        step("writing report")
        write_report(result, Path(output_dir))
    return result
