"""`tomato-nerf synth OUTPUT`: render a synthetic tomato plant as a nerfstudio dataset with exact ground truth."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro
from typing_extensions import Annotated

from tomato_nerf.synth.scene_folder import SceneInfo


@dataclass
class Synth:
    """Render a procedural tomato plant in a pot from cameras circling it at constant height.

    Writes images/, masks/, depth/ (uint16 mm), transforms.json (nerfstudio), gt_points.ply (the true
    surface), traits_truth.json (every fruit, the plant's height), scene.json and preview.png to OUTPUT.
    Train with e.g. `ns-train tomato-nerf --data OUTPUT`; measure with `tomato-nerf traits`.
    """

    output: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="OUTPUT")]
    """Folder to create (or an earlier synth scene to replace)."""
    kind: Literal["tomato", "cherry"] = "tomato"
    """tomato: 6-10 large fruit (radius 3-4 cm); cherry: 30-60 small fruit (radius 1-1.5 cm)."""
    views: int = 100
    """Number of camera views, evenly spaced around the plant (every 8th is a test view)."""
    res: int = 128
    """Image width and height in pixels."""
    seed: int = 0
    """Random seed: the same seed and kind give the same plant and images."""
    fov: float = 50.0
    """Field of view of the (square) pinhole camera, degrees."""
    elevation: float = 10.0
    """Cameras look down at the plant's centre from this angle (degrees); their height is constant."""
    height_jitter: float = 0.0
    """Random camera height offsets in [-j, j] metres (a hand-held phone); 0 = exact circle."""
    supersample: int = 3
    """s x s rays per pixel for colour (odd; mask and depth use the centre ray)."""
    gt_points: int = 200_000
    """Number of points in gt_points.ply."""
    background: Literal["infinity", "near"] = "infinity"
    """infinity: a greenhouse at infinity (colour depends on the ray direction only); near: a textured floor,
    walls 2.4-3.7 m away and neighbouring plants 1.5-3 m away, ray-cast with parallax (masks stay the target's)."""
    background_texture: Literal["random", "regular"] = "random"
    """With --background near. random: non-repeating concrete and corrugated walls, neighbours of other seeds;
    regular: what a greenhouse looks like to SfM: identical 0.3 m floor tiles, identical glass panes, posts
    and pipes at a fixed period, and eight exact copies of the target on a square grid around it."""
    wobble: float = 0.0
    """Smooth hand-held path: camera height and orbit radius vary sinusoidally (3 and 2 periods per turn)
    with this amplitude in metres; 0 = exact circle."""
    video: bool = False
    """Also write OUTPUT/video.mp4 (H.264, yuv444p): frame k (0-based) = view k, in orbit order. With
    `process-data video OUTPUT/video.mp4 --every N` the source 'video.mp4#k' is view k."""
    specular: bool = False
    """Glossy fruit: view-dependent (Blinn-Phong) highlights."""
    exposure_drift: bool = False
    """Per-frame exposure and white-balance drift, like a phone's auto-exposure (gains in scene.json)."""
    marker_size: float = 0.0
    """A printed ArUco marker (DICT_4X4_50, white margin of two cells) flat on the ground beside the pot: the side
    of its black square in metres (e.g. 0.10, as `process-data --marker-size 0.10`); 0 = no marker. Not plant
    (masks and truth stay the plant's); its true corners are written to scene.json ('marker')."""
    marker_id: int = 0
    """Id of that marker in DICT_4X4_50 (0-49)."""
    age: Optional[float] = None
    """Days since the plant's first leaf: a plant that grows (a leaf every 2.3 days, a truss every third leaf from
    the seventh, fruit that swell and ripen), the same seed keeping its older organs at a later age -- two visits
    of one plant. None = the kind's plant, not grown."""

    def main(self) -> SceneInfo:
        from tomato_nerf.progress import progress_bar
        from tomato_nerf.synth.scene import make_scene

        with progress_bar() as bar:
            task = bar.add_task("rendering views", total=self.views)
            info = make_scene(
                self.output,
                kind=self.kind,
                views=self.views,
                res=self.res,
                seed=self.seed,
                fov_deg=self.fov,
                elevation_deg=self.elevation,
                height_jitter=self.height_jitter,
                supersample=self.supersample,
                gt_points=self.gt_points,
                background=self.background,
                specular=self.specular,
                exposure_drift=self.exposure_drift,
                background_texture=self.background_texture,
                wobble=self.wobble,
                video=self.video,
                marker_size=self.marker_size,
                marker_id=self.marker_id,
                age_days=self.age,
                progress=lambda done, total: bar.update(task, completed=done),
            )
        print(summary(info))
        if self.marker_size > 0:
            print(marker_line(info))
        return info


def marker_line(info: SceneInfo) -> str:
    """Where the scene's printed marker lies (from scene.json)."""
    import json

    marker = json.loads(info.scene_json.read_text())["marker"]
    x, y, _ = marker["centre"]
    return (
        f"Marker: {marker['dictionary']} id {marker['id']}, {marker['size']:g} m black square, at ({x:.3f}, {y:.3f}) m on the "
        f"ground beside the pot, whole in {marker['views_seeing_whole_sheet']} of {info.views} views; true corners in scene.json."
    )


def summary(info: SceneInfo) -> str:
    """One paragraph describing a written scene."""
    size = [hi - lo for lo, hi in zip(info.bbox_min, info.bbox_max)]
    return (
        f"Wrote a {info.kind} plant (seed {info.seed}) to {info.path}: {info.plant_height:.2f} m tall incl. pot, "
        f"{size[0]:.2f} x {size[1]:.2f} m wide, {info.fruit_count} fruit; {info.views} views of {info.res}x{info.res} px "
        f"({len(info.train_indices)} train, {len(info.test_indices)} test) from a {info.orbit_radius:.2f} m orbit at "
        f"{info.camera_height:.2f} m height, field of view {info.fov_deg:g} deg, in {info.seconds:.1f} s. "
        f"Ground truth: masks/, depth/ (uint16 mm), gt_points.ply, traits_truth.json; contact sheet: {info.preview.name}."
        + (f" Background: near, {info.background_texture} texture." if info.background == "near" else "")
        + (f" Video: {info.video_path.name} (frame k = view k)." if info.video else "")
    )
