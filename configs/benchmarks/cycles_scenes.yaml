# The Cycles world's scenes (benchmarks/cycles_world, issue 27): rendered once into .cache/cycles_scenes/<name>
# by `python -m benchmarks.cycles_world --scenes NAME ...` (the optional `worlds` extra: bpy).
# video: true films the same plant as an H.264 video with a walking phone's motion blur (else photos).
# split: tuning scenes are free to look at; release scenes are rendered and run once at the end of a round.
# Every scene: a 0.15 m ArUco marker on the floor, a greenhouse row (heating pipes, neighbours 1.8 m along the row
# and 2.6 m across, gutters, a glass roof), sun and sky, the phone's exposure drift, k1 = -0.04 and sensor noise.
defaults: {views: 40, res: 256, elevation_deg: 20.0, radius: 1.1, marker_size: 0.15}
scenes:
  cycles-tomato-s2001: {kind: tomato, seed: 2001, split: tuning}
  cycles-cherry-s2002: {kind: cherry, seed: 2002, split: tuning}
  cycles-tomato-s2001-video: {kind: tomato, seed: 2001, split: tuning, video: true}
  cycles-tomato-s3001: {kind: tomato, seed: 3001, split: release}
  cycles-tomato-s3002: {kind: tomato, seed: 3002, split: release}
  cycles-cherry-s3003: {kind: cherry, seed: 3003, split: release}
  cycles-cherry-s3004: {kind: cherry, seed: 3004, split: release}
  cycles-tomato-s3001-video: {kind: tomato, seed: 3001, split: release, video: true}
  cycles-tomato-s3002-video: {kind: tomato, seed: 3002, split: release, video: true}
  cycles-cherry-s3003-video: {kind: cherry, seed: 3003, split: release, video: true}
  cycles-cherry-s3004-video: {kind: cherry, seed: 3004, split: release, video: true}
