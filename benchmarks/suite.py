"""The benchmark suite as data: which runs each block makes, in which order, into which results file.

Runs that are compared with each other are adjacent, so ``--parallel 2`` puts them side by side (same load).
A run is identified by (method, scene, budget, overrides, tag): a results file that already holds a row with
that key is not run again (resume).
"""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

RESULTS = Path(__file__).resolve().parent / "results"
METHODS = ("tiny-nerf", "tomato-nerf-fast", "tomato-nerf", "tomato-nerf-big", "nerfacto")


@dataclass(frozen=True)
class RunSpec:
    """One ``benchmarks.run_one`` invocation."""

    method: str
    scene: str
    budget_s: float
    overrides: Tuple[Tuple[str, object], ...] = ()
    tag: str = ""
    results: str = "suite.jsonl"

    @property
    def key(self) -> str:
        return run_key(self.method, self.scene, self.budget_s, dict(self.overrides), self.tag)

    @property
    def label(self) -> str:
        extra = f" [{self.tag}]" if self.tag else ""
        return f"{self.method} on {self.scene}, {self.budget_s:g} s{extra}"

    def set_args(self) -> List[str]:
        return [f"{key}={value!r}" for key, value in self.overrides]


def parse_overrides(items: List[str]) -> Dict[str, object]:
    """``["a=1", "datamanager.b=False"]`` -> ``{"a": 1, "datamanager.b": False}`` (values are python literals)."""
    overrides: Dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"error: --set {item!r}: expected key=value")
        try:
            overrides[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[key] = value  # a bare word, e.g. a Literal choice
    return overrides


def run_key(method: str, scene: str, budget_s: float, overrides: Dict[str, object], tag: str) -> str:
    """The identity of a run, as stored in (and recomputed from) a results row."""
    return json.dumps([method, scene, float(budget_s), sorted(overrides.items()), tag], default=str)


def row_key(row: dict) -> str:
    return run_key(row["method"], row["scene"], row["budget_s"], row.get("overrides") or {}, row.get("tag", ""))


@dataclass
class Block:
    """A named group of runs written to one results file (``kind="step"``: the step-speed benchmark instead)."""

    name: str
    description: str
    runs: List[RunSpec] = field(default_factory=list)
    kind: str = "runs"


ABLATIONS: Dict[str, Dict[str, object]] = {
    "full": {},
    "silhouette-off": {"silhouette_loss_mult": 0.0},
    "density-off": {"density_loss_mult": 0.0},
    "smoothness-off": {"smoothness_loss_mult": 0.0},
    "multiscale-off": {"datamanager.multiscale": False},
    "footprint-off": {"footprint_attenuation": False},
}

# citrus mini-NeRF study with tiny-nerf: (tag, scene, overrides); the baseline is 6 bands, 8 layers, 64 samples.
CITRUS: List[Tuple[str, str, Dict[str, object]]] = [
    ("baseline", "lego-100", {}),
    ("bands-24", "lego-100", {"num_frequencies": 24}),
    ("layers-16", "lego-100", {"num_layers": 16}),
    ("samples-32", "lego-100", {"num_samples": 32}),
    ("samples-128", "lego-100", {"num_samples": 128}),
    ("res-200", "lego-200", {}),
    ("train-25", "lego-100-train25", {}),
    ("train-50", "lego-100-train50", {}),
    ("baseline", "synth-tomato-64", {}),
    ("bands-24", "synth-tomato-64", {"num_frequencies": 24}),
    ("layers-16", "synth-tomato-64", {"num_layers": 16}),
    ("samples-32", "synth-tomato-64", {"num_samples": 32}),
    ("samples-128", "synth-tomato-64", {"num_samples": 128}),
]


def _runs(methods: Sequence[str], scenes: Sequence[str], budgets: Sequence[float], results: str, tag: str = "") -> List[RunSpec]:
    """Every method on every scene at every budget; the methods of one (scene, budget) are adjacent."""
    return [RunSpec(m, s, float(b), (), tag, results) for b in budgets for s in scenes for m in methods]


def coverage_runs(budget: float) -> List[RunSpec]:
    """Our presets on every scene first, then nerfacto's (its CPU evaluation alone takes 6-50 minutes a scene).

    nerfacto skips synth-tomato-128 here: it has its 10- and 30-minute rows there (blocks equal-10min, long).
    """
    scenes = ["synth-tomato-128", "synth-cherry-128", "lego-100", "lego-200", "fern"]
    ours = [m for m in METHODS if m != "nerfacto"]
    return _runs(ours, scenes, [budget], "coverage.jsonl") + _runs(["nerfacto"], scenes[1:], [budget], "coverage.jsonl")


def blocks(quick: bool = False, coverage_budget: float = 150.0, citrus_budget: float = 150.0) -> List[Block]:
    """The suite, in the order it runs (a: step speed ... f: citrus study)."""
    if quick:
        return [
            Block(
                "quick",
                "smoke run: every method on synth-tomato-64 for 20 s",
                _runs(METHODS, ["synth-tomato-64"], [20.0], "quick.jsonl", tag="quick"),
            )
        ]
    ablation = [
        RunSpec("tomato-nerf-fast", "synth-tomato-128", 300.0, tuple(sorted(o.items())), f"ablation/{name}", "ablation.jsonl")
        for name, o in ABLATIONS.items()
    ]
    citrus = [
        RunSpec("tiny-nerf", scene, citrus_budget, tuple(sorted(o.items())), f"citrus/{name}", "citrus.jsonl")
        for name, scene, o in CITRUS
    ]
    return [
        Block("step", "one training step, 4096 rays, interleaved: nerfacto vs tomato-nerf-fast vs tomato-nerf", kind="step"),
        Block(
            "equal-10min",
            "10-minute budget on synth-tomato-128: nerfacto vs tomato-nerf-fast side by side",
            _runs(["nerfacto", "tomato-nerf-fast"], ["synth-tomato-128"], [600.0], "equal_budget.jsonl"),
        ),
        Block("ablation", "tomato-nerf-fast, 5-minute budget, one part off at a time", ablation),
        Block(
            "long",
            "30-minute budget: nerfacto vs tomato-nerf on synth-tomato-128, then on fern",
            _runs(["nerfacto", "tomato-nerf"], ["synth-tomato-128", "fern"], [1800.0], "long.jsonl"),
        ),
        Block(
            "coverage",
            f"every method on every scene at {coverage_budget:g} s",
            coverage_runs(coverage_budget),
        ),
        Block("citrus", f"citrus study with tiny-nerf at {citrus_budget:g} s", citrus),
        Block("multiscale", "tomato-nerf-fast, 10 minutes: multiscale training on vs off, then scale loss weights s^p", multiscale_runs(600.0)),
    ]


def multiscale_runs(budget: float) -> List[RunSpec]:
    """tomato-nerf-fast on synth-tomato-128 with multiscale training on (the preset) and off, to run side by side;
    score the off run at every scale afterwards (benchmarks/rescore_scales.py; keep its model: --keep-work).
    Then the scale loss weights s^p at p = 0 and 1 beside the preset's p = 2 (three runs at once: run the block twice
    at the same time, one with ``--skip-tags multiscale/on-p2``, the other with the two p tags skipped)."""
    fast, scene, out = "tomato-nerf-fast", "synth-tomato-128", "multiscale.jsonl"
    off = (("datamanager.multiscale", False),)
    runs = [RunSpec(fast, scene, budget, (), "multiscale/on", out), RunSpec(fast, scene, budget, off, "multiscale/off", out)]
    runs += [RunSpec(fast, scene, budget, (("datamanager.scale_loss_exponent", p),), f"multiscale/loss-p{p:g}", out) for p in (0.0, 1.0)]
    return runs + [RunSpec(fast, scene, budget, (), "multiscale/on-p2", out)]
