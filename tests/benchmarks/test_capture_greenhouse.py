"""benchmarks.capture_greenhouse without SfM: status rules, error lines, kinds and the markdown table."""

from __future__ import annotations

from benchmarks.capture_greenhouse import KINDS, SEEDS, error_line, markdown_table, status_of


def test_a_success_with_wrong_poses_is_flagged_and_a_clean_refusal_is_not():
    """Catches the one outcome issue 13 forbids (exit 0, poses off) being reported as ok, and a traceback
    counted as a clean one-line refusal."""
    assert status_of(0, None, 0.95) == "ok"
    assert status_of(0, None, 0.5) == "WRONG" and status_of(0, None, None) == "WRONG"
    stderr = "Decoding...\nerror: capture: camera centres are collinear -- re-film moving around the plant\n"
    assert error_line(stderr) == "error: capture: camera centres are collinear -- re-film moving around the plant"
    assert status_of(2, error_line(stderr), None) == "refused"
    crash = "Traceback (most recent call last):\n  File x\nValueError: boom\n"
    assert error_line(crash) == "ValueError: boom" and status_of(1, error_line(crash), None) == "crash"
    assert status_of(None, None, None) == "timeout"


def test_kinds_and_table():
    """Catches a video kind whose expected frame count does not follow --every, benchmark seeds the tests use,
    and a table that shows an old row instead of the newest of a kind x seed."""
    assert KINDS["near-random-video"].expected_frames == 40 and KINDS["near-regular-images"].expected_frames == 40
    assert KINDS["near-regular-images"].scene_args(101)["background_texture"] == "regular"
    assert not set(SEEDS) & {0, 2, 3, 4, 5}
    base = dict(benchmark="capture_greenhouse", kind="near-random-images", seed=101, expected_frames=40, exit_code=0,
                load_average_start=[1.5, 1, 1], seconds=80.0, mask_method="sfm-colour")
    old = dict(base, status="WRONG", registered=40, fraction_ok=0.2, rotation_deg_median=3.0, position_rel_median=0.05,
               mask_iou_mean=0.2, mask_iou_min=0.1)
    new = dict(base, status="ok", registered=39, fraction_ok=0.95, rotation_deg_median=0.31, position_rel_median=0.004,
               mask_iou_mean=0.9, mask_iou_min=0.8)
    refused = dict(base, kind="near-regular-images", exit_code=2, status="refused", error="error: collinear cameras")
    table = markdown_table([old, refused, new])
    lines = table.splitlines()
    assert len(lines) == 4 and "0 / ok" in lines[2] and "39 / 40" in lines[2] and "95" in lines[2] and "0.31" in lines[2]
    assert "0.40" in lines[2] and "0.900 / 0.800" in lines[2] and "WRONG" not in table
    assert "2 / refused: error: collinear cameras" in lines[3] and "– / 40" in lines[3]


def test_the_sweep_verdict_tells_a_clean_refusal_from_a_silent_failure():
    from benchmarks.capture_conditions import CONDITIONS, verdict

    good = dict(status="ok", fraction_ok=0.95, mask_iou_mean=0.9, mask_iou_min=0.8)
    assert verdict(good) == "pass"
    assert verdict(dict(good, mask_iou_mean=0.06, mask_iou_min=0.03)) == "SILENT"  # exit 0 with garbage masks
    assert verdict(dict(good, status="WRONG", fraction_ok=0.81)) == "SILENT"  # exit 0 with poses off
    assert verdict(dict(status="refused")) == "refused"
    assert verdict(dict(good, mask_iou_mean=None, mask_iou_min=None)) == "no-masks"
    assert CONDITIONS["down30"].scene_args(301)["elevation_deg"] == 30.0
    assert CONDITIONS["arc180"].scene_args(301)["path"].arc_deg == 180.0
    assert len({kind.scene_id(301) for kind in CONDITIONS.values()}) == len(CONDITIONS)  # no two share a cache folder
