#!/bin/bash
# 6 toy synth plants (tomato + cherry, seeds 1-3, 16 views at 32 px) through `tomato-nerf batch` with the local Ray
# default: bash benchmarks/batch_six_plants.sh [REPO] [WORK_DIR]; prints the wall time and summary.md.
set -e
REPO=${1:-/work/main}; W=${2:-/tmp/batch6}
rm -rf $W; mkdir -p $W
cd $W
for k in tomato cherry; do for s in 1 2 3; do
  $REPO/.venv/bin/tomato-nerf synth $W/$k$s --kind $k --seed $s --views 16 --res 32 --supersample 1 --gt-points 2000 > /dev/null 2>&1
done; done
{ echo "name,scene,truth"; for k in tomato cherry; do for s in 1 2 3; do echo "$k$s,$k$s,$k$s/gt_points.ply"; done; done; } > plants.csv
start=$(date +%s)
$REPO/.venv/bin/tomato-nerf batch plants.csv --output-dir out --method tiny-nerf --max-iterations 5 --rays-per-batch 64 --num-points 500 2>&1 | tail -15
echo "wall $(( $(date +%s) - start )) s"
cat out/summary.md
