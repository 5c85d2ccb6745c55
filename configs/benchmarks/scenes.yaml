# The benchmark scenes, built on demand into .cache/benchmark_scenes/ (benchmarks/scenes.py; read into
# benchmarks.scenes.ScenesConfig). Synthetic scenes carry their true surface.
#
# scene               source                                          test views
# synth-tomato-128    `tomato-nerf synth` tomato, 100 views, 128 px   every 8th view (13), true surface known
# synth-cherry-128    `tomato-nerf synth` cherry, 100 views, 128 px   every 8th view (13), true surface known
# synth-tomato-64     `tomato-nerf synth` tomato, 48 views, 64 px     every 8th view (6), true surface known
# synth-tomato-near-128   as synth-tomato-128 with `--background near` (floor, walls, neighbour plants, parallax)
# greenhouse-tomato-128   as synth-tomato-near-128 plus `--specular --exposure-drift` (the realistic scene)
# synth-{tomato,cherry}-256-s21/-s22  `synth` at 256 px, 100 views, seeds 21 / 22 (no test uses them): the traits
#                     block (fruit count, diameters, height against traits_truth.json)
# capture-near-random-s101/-s102  the capture benchmark's near-random-images captures (40 views, 256 px, floor,
#                     walls, look-alike neighbours; benchmarks/capture_greenhouse.py) after `process-data`: its
#                     poses and masks; test views as process-data's split; the cloud is mapped into the truth's
#                     frame by the camera-centre similarity before C2C (20k true surface points)
# capture-marker-down20-s301  the capture-condition sweep's marker-down20 capture (benchmarks/capture_conditions.py:
#                     48 views, 288 px, 20 deg down, a 0.15 m ArUco marker on the floor; tuning seed 301) after
#                     `process-data --marker-size 0.15`: its poses, masks and marker scale (metres); C2C as above;
#                     traits measured in the processed frame at the marker's scale against traits_truth.json
# capture-marker-down20-s1011  the same on the sweep's first release seed (run once, after the release sweep)
# cycles-*            a scene of the Cycles world (configs/benchmarks/cycles_scenes.yaml, benchmarks/cycles_world)
#                     after `process-data --marker-size 0.15` (benchmarks.cycles_capture's run): its poses, masks
#                     and marker scale; C2C and traits against the scene's truth as for capture scenes
# lego-100, lego-200, lego-400  ../shared/data/lego400 at 100 / 200 / 400 px (400: the GPU check)  official test split (lego_test_views of its
#                                                                     200, evenly spaced, to keep CPU eval short)
# lego-100-train25/50 lego-100 with the first 25 / 50 official train  as lego-100
#                     images (citrus study: number of train images)
# fern                ../shared/data/fern images_8 (504x378, LLFF)    every llff_hold-th image (0, 8, 16) as LLFF's
#                                                                     `llffhold = 8`; no true surface

# LLFF / NeRF convention: every 8th image is held out for testing
llff_hold: 8
# of lego's official 200 test views, this many, evenly spaced: nerfacto renders ~1k rays/s on a CPU
lego_test_views: 8
# of lego's official validation views
lego_val_views: 4

scenes:
  synth-tomato-128: {kind: synth, plant: tomato, views: 100, resolution: 128}
  synth-cherry-128: {kind: synth, plant: cherry, views: 100, resolution: 128}
  synth-tomato-64: {kind: synth, plant: tomato, views: 48, resolution: 64}
  synth-tomato-near-128: {kind: synth, plant: tomato, views: 100, resolution: 128, background: near}
  greenhouse-tomato-128: {kind: synth, plant: tomato, views: 100, resolution: 128, background: near, specular: true, exposure_drift: true}
  synth-tomato-256-s21: {kind: synth, plant: tomato, views: 100, resolution: 256, seed: 21}
  synth-tomato-256-s22: {kind: synth, plant: tomato, views: 100, resolution: 256, seed: 22}
  synth-cherry-256-s21: {kind: synth, plant: cherry, views: 100, resolution: 256, seed: 21}
  synth-cherry-256-s22: {kind: synth, plant: cherry, views: 100, resolution: 256, seed: 22}
  synth-tomato-256-s31: {kind: synth, plant: tomato, views: 100, resolution: 256, seed: 31}
  synth-cherry-256-s31: {kind: synth, plant: cherry, views: 100, resolution: 256, seed: 31}
  synth-cherry-256-s32: {kind: synth, plant: cherry, views: 100, resolution: 256, seed: 32}
  capture-near-random-s101: {kind: capture, capture: near-random-images, seed: 101}
  capture-near-random-s102: {kind: capture, capture: near-random-images, seed: 102}
  capture-marker-down20-s301: {kind: capture, capture: marker-down20, seed: 301}
  capture-marker-down20-s1011: {kind: capture, capture: marker-down20, seed: 1011, split: release}
  cycles-tomato-s2001: {kind: cycles, capture: cycles-tomato-s2001}
  cycles-cherry-s2002: {kind: cycles, capture: cycles-cherry-s2002}
  cycles-tomato-s3001: {kind: cycles, capture: cycles-tomato-s3001, split: release}
  cycles-tomato-s3002: {kind: cycles, capture: cycles-tomato-s3002, split: release}
  cycles-cherry-s3003: {kind: cycles, capture: cycles-cherry-s3003, split: release}
  cycles-cherry-s3004: {kind: cycles, capture: cycles-cherry-s3004, split: release}
  lego-100: {kind: lego, resolution: 100}
  lego-200: {kind: lego, resolution: 200}
  lego-400: {kind: lego, resolution: 400}
  lego-100-train25: {kind: lego-subset, resolution: 100, train_images: 25}
  lego-100-train50: {kind: lego-subset, resolution: 100, train_images: 50}
  fern: {kind: fern, downscale: 8}
