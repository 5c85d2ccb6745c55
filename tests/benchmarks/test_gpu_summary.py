"""`benchmarks.gpu_summary`: steps per second against nerfacto's and the time to a training PSNR, from rows' curves."""

from __future__ import annotations

import pytest

from benchmarks.gpu_summary import first_time_at, summarise


def _row(method: str, steps_per_s: float, psnr_rate: float) -> dict:
    curve = [{"t": float(t), "step": int(t * steps_per_s), "train_psnr": 20.0 + psnr_rate * t} for t in range(0, 61, 5)]
    return {"scene": "lego-400", "method": method, "train_curve": curve, "machine": {"gpu": "H100"}}


def test_ratio_to_nerfacto_and_time_to_psnr():
    table = summarise([_row("tomato-nerf", 40.0, 0.5), _row("nerfacto", 10.0, 0.2)])
    ours, theirs = table["lego-400"]["tomato-nerf"], table["lego-400"]["nerfacto"]
    assert ours["vs_nerfacto"] == pytest.approx(4.0) and theirs["vs_nerfacto"] == pytest.approx(1.0)
    assert ours["seconds_to_30_db"] == 20.0 and ours["seconds_to_33_db"] == 30.0  # 20 + 0.5 t: first sample at or over
    assert theirs["seconds_to_33_db"] is None  # 20 + 0.2 * 60 = 32 dB at the end: never reached
    assert first_time_at([{"t": 1.0, "train_psnr": None}], 30.0) is None
