# The benchmark suite as data (read into benchmarks.suite.SuiteConfig): which runs each block makes, in
# which order, into which results file. `python -m benchmarks` runs the blocks in this order.
#
# A run is identified by (method, scene, budget, overrides, tag): a results file that already holds a row
# with that key is not run again (resume). Runs that are compared with each other are adjacent, so
# `--parallel 2` puts them side by side (same load).
#
# A block's runs are its `grids` (every method on every scene at every budget; the methods of one
# (scene, budget) adjacent), then its `runs`; a run or grid without a method / scene / budget takes the
# block's. `overrides` set fields of the method's model (`name: value`) or of its data manager
# (`datamanager.name: value`); the YAML type is the override's type (0.0 is a float, false a bool).
# `{budget_s:g}` in a description is the block's budget (`--coverage-budget` / `--citrus-budget` set it).

methods: [tiny-nerf, tomato-nerf-fast, tomato-nerf, tomato-nerf-big, nerfacto]

quick:
  name: quick
  description: "smoke run: every method on synth-tomato-64 for {budget_s:g} s"
  results: quick.jsonl
  budget_s: 20
  grids:
    - {methods: [tiny-nerf, tomato-nerf-fast, tomato-nerf, tomato-nerf-big, nerfacto], scenes: [synth-tomato-64], tag: quick}

blocks:
  - name: step
    description: "one training step, 4096 rays, interleaved: nerfacto vs tomato-nerf-fast vs tomato-nerf"
    kind: step
    scene: synth-tomato-128
    rays: 4096
    steps: 5
    results: step_speed.jsonl

  - name: equal-10min
    description: "10-minute budget on synth-tomato-128: nerfacto vs tomato-nerf-fast side by side"
    results: equal_budget.jsonl
    grids:
      - {methods: [nerfacto, tomato-nerf-fast], scenes: [synth-tomato-128], budgets_s: [600]}

  - name: ablation
    description: "tomato-nerf-fast, 5-minute budget, one part off at a time"
    results: ablation.jsonl
    method: tomato-nerf-fast
    scene: synth-tomato-128
    budget_s: 300
    runs:
      - {tag: ablation/full}
      - {tag: ablation/silhouette-off, overrides: {silhouette_loss_mult: 0.0}}
      - {tag: ablation/density-off, overrides: {density_loss_mult: 0.0}}
      - {tag: ablation/smoothness-off, overrides: {smoothness_loss_mult: 0.0}}
      - {tag: ablation/multiscale-off, overrides: {datamanager.multiscale: false}}
      - {tag: ablation/footprint-off, overrides: {footprint_attenuation: false}}

  - name: long
    description: "30-minute budget: nerfacto vs tomato-nerf on synth-tomato-128, then on fern"
    results: long.jsonl
    grids:
      - {methods: [nerfacto, tomato-nerf], scenes: [synth-tomato-128, fern], budgets_s: [1800]}

  # our presets on every scene first, then nerfacto's (its CPU evaluation alone takes 6-50 minutes a scene);
  # nerfacto skips synth-tomato-128 here: it has its 10- and 30-minute rows there (blocks equal-10min, long)
  - name: coverage
    description: "every method on every scene at {budget_s:g} s"
    results: coverage.jsonl
    budget_s: 150
    grids:
      - methods: [tiny-nerf, tomato-nerf-fast, tomato-nerf, tomato-nerf-big]
        scenes: [synth-tomato-128, synth-cherry-128, lego-100, lego-200, fern]
      - {methods: [nerfacto], scenes: [synth-cherry-128, lego-100, lego-200, fern]}

  # citrus mini-NeRF study with tiny-nerf; the baseline is 6 bands, 8 layers, 64 samples
  - name: citrus
    description: "citrus study with tiny-nerf at {budget_s:g} s"
    results: citrus.jsonl
    method: tiny-nerf
    budget_s: 150
    runs:
      - {tag: citrus/baseline, scene: lego-100}
      - {tag: citrus/bands-24, scene: lego-100, overrides: {num_frequencies: 24}}
      - {tag: citrus/layers-16, scene: lego-100, overrides: {num_layers: 16}}
      - {tag: citrus/samples-32, scene: lego-100, overrides: {num_samples: 32}}
      - {tag: citrus/samples-128, scene: lego-100, overrides: {num_samples: 128}}
      - {tag: citrus/res-200, scene: lego-200}
      - {tag: citrus/train-25, scene: lego-100-train25}
      - {tag: citrus/train-50, scene: lego-100-train50}
      - {tag: citrus/baseline, scene: synth-tomato-64}
      - {tag: citrus/bands-24, scene: synth-tomato-64, overrides: {num_frequencies: 24}}
      - {tag: citrus/layers-16, scene: synth-tomato-64, overrides: {num_layers: 16}}
      - {tag: citrus/samples-32, scene: synth-tomato-64, overrides: {num_samples: 32}}
      - {tag: citrus/samples-128, scene: synth-tomato-64, overrides: {num_samples: 128}}

  # multiscale training on (the preset) and off, side by side; score the off run at every scale afterwards
  # (benchmarks/rescore_scales.py; keep its model: --keep-work). Then the scale loss weights s^p at p = 0 and 1
  # beside the preset's p = 2 (three runs at once: run the block twice at the same time, one with
  # `--skip-tags multiscale/on-p2`, the other with the two p tags skipped).
  - name: multiscale
    description: "tomato-nerf-fast, 10 minutes: multiscale training on vs off, then scale loss weights s^p"
    results: multiscale.jsonl
    method: tomato-nerf-fast
    scene: synth-tomato-128
    budget_s: 600
    runs:
      - {tag: multiscale/on}
      - {tag: multiscale/off, overrides: {datamanager.multiscale: false}}
      - {tag: multiscale/loss-p0, overrides: {datamanager.scale_loss_exponent: 0.0}}
      - {tag: multiscale/loss-p1, overrides: {datamanager.scale_loss_exponent: 1.0}}
      - {tag: multiscale/on-p2}

  - name: background
    description: "issue 12: a near background (floor, walls, neighbours) vs one at infinity, 10 minutes: the background model the data chose, the direction-only one forced, and nerfacto"
    results: background.jsonl
    method: tomato-nerf-fast
    budget_s: 600
    runs:
      - {scene: synth-tomato-near-128, tag: near-auto}
      - {scene: synth-tomato-128, tag: infinity-auto}
      - {scene: synth-tomato-near-128, method: nerfacto, tag: near-nerfacto}
      - {scene: synth-tomato-near-128, tag: near-direction, overrides: {background_model: direction}}

  # issue 14: traits after the fast preset's 10 minutes on two plants of each kind (seeds no test uses); the
  # speed/accuracy trade at 2.5 and 5 minutes is the traits-budgets block; clouds of 100k plant points (ns-export)
  - name: traits
    description: "issue 14: tomato-nerf-fast's plant traits (fruit count, diameters, height) against the synth truth after 10 minutes"
    results: traits.jsonl
    method: tomato-nerf-fast
    export_points: 100000
    runs:
      - {scene: synth-tomato-256-s21, budget_s: 600, tag: traits}
      - {scene: synth-cherry-256-s21, budget_s: 600, tag: traits}
      - {scene: synth-tomato-256-s22, budget_s: 600, tag: traits}
      - {scene: synth-cherry-256-s22, budget_s: 600, tag: traits}

  # issue 12 item 4: the whole chain as a user runs it, on the capture benchmark's greenhouse captures
  - name: chain
    description: "issue 12: process-data's own poses and masks on greenhouse captures -> tomato-nerf-fast 10 minutes -> cloud vs the true surface"
    results: chain.jsonl
    method: tomato-nerf-fast
    budget_s: 600
    runs:
      - {scene: capture-near-random-s102, tag: chain}
      - {scene: capture-near-random-s101, tag: chain}

  # issue 26: the chain to traits on the downward-looking capture with a marker (tuning seed 301 only: release seeds
  # are run once at the end of a round); targets: fruit count within 1, median diameter error <= 8 %, height within
  # 2 %, marker scale within 1 %; clouds of 100k plant points as the traits block
  - name: chain-traits
    description: "issue 26: process-data with a 0.15 m marker on a 20-deg-down capture -> tomato-nerf-fast 10 minutes -> traits at the marker's scale against the synth truth"
    results: chain_traits.jsonl
    method: tomato-nerf-fast
    budget_s: 600
    export_points: 100000
    runs:
      - {scene: capture-marker-down20-s301, tag: chain-traits}

  # issue 26: the same chain on the sweep's first release seed, once, after the release sweep (it reuses that
  # sweep's process-data run, .cache/capture_runs/marker-down20-s<seed>)
  - name: chain-traits-release
    description: "issue 26: the chain-traits block on the capture-condition sweep's first release seed (run once)"
    results: chain_traits.jsonl
    method: tomato-nerf-fast
    budget_s: 600
    export_points: 100000
    runs:
      - {scene: capture-marker-down20-s1011, tag: chain-traits-release}

  # issue 14: the plants the export settings and the fruit finder are tuned on (seed 31; a second cherry, 32, for its
  # crowded trusses), trained as the traits block trains (10 minutes), kept apart from the plants it reports
  - name: traits-tuning
    description: "issue 14: tomato-nerf-fast runs kept to choose the exporter's settings on (python -m benchmarks.depth_fraction)"
    results: traits_tuning.jsonl
    method: tomato-nerf-fast
    export_points: 100000
    runs:
      - {scene: synth-tomato-256-s31, budget_s: 600, tag: tuning}
      - {scene: synth-cherry-256-s31, budget_s: 600, tag: tuning}
      - {scene: synth-cherry-256-s32, budget_s: 600, tag: tuning}

  - name: traits-budgets
    description: "issue 14: the same traits at 2.5 and 5 minutes on the first plant of each kind (the speed/accuracy trade)"
    results: traits.jsonl
    method: tomato-nerf-fast
    export_points: 100000
    runs:
      - {scene: synth-tomato-256-s21, budget_s: 150, tag: traits}
      - {scene: synth-cherry-256-s21, budget_s: 150, tag: traits}
      - {scene: synth-tomato-256-s21, budget_s: 300, tag: traits}
      - {scene: synth-cherry-256-s21, budget_s: 300, tag: traits}

