"""The benchmark suite: ``configs/benchmarks/suite.yaml`` read into dataclasses, expanded into runs.

A run is identified by (method, scene, budget, overrides, tag): a results file that already holds a row with
that key is not run again (resume). Runs that are compared with each other are adjacent, so ``--parallel 2``
puts them side by side (same load).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Literal, NoReturn, Optional, Tuple

from benchmarks.yaml_config import CONFIGS, Scalar, load
from tomato_nerf.errors import InputError

RESULTS = Path(__file__).resolve().parent / "results"
SUITE_YAML = CONFIGS / "benchmarks" / "suite.yaml"

Overrides = Dict[str, Scalar]
"""Per-run fields: ``name`` of the method's model config, or ``datamanager.name`` of its data manager config."""


@dataclass(frozen=True)
class RunSpec:
    """One ``benchmarks.run_one`` invocation."""

    method: str
    scene: str
    budget_s: float
    overrides: Tuple[Tuple[str, object], ...] = ()
    tag: str = ""
    results: str = "suite.jsonl"
    export_points: Optional[int] = None
    """points ns-export keeps (None: run_one's default); not part of the run's identity"""

    @property
    def key(self) -> str:
        return run_key(self.method, self.scene, self.budget_s, dict(self.overrides), self.tag)

    @property
    def label(self) -> str:
        extra = f" [{self.tag}]" if self.tag else ""
        return f"{self.method} on {self.scene}, {self.budget_s:g} s{extra}"

    def override_args(self) -> List[str]:
        """``--overrides name value ...`` for run_one's command line (values as tyro parses them back)."""
        return ["--overrides", *[str(part) for item in self.overrides for part in item]] if self.overrides else []


def run_key(method: str, scene: str, budget_s: float, overrides: Dict[str, object], tag: str) -> str:
    """The identity of a run, as stored in (and recomputed from) a results row."""
    return json.dumps([method, scene, float(budget_s), sorted(overrides.items()), tag], default=str)


def row_key(row: dict) -> str:
    return run_key(row["method"], row["scene"], row["budget_s"], row.get("overrides") or {}, row.get("tag", ""))


@dataclass
class GridConfig:
    """Every method on every scene at every budget; the methods of one (scene, budget) are adjacent."""

    methods: List[str]
    scenes: Optional[List[str]] = None  # default: the block's scene
    budgets_s: Optional[List[float]] = None  # default: the block's budget
    tag: str = ""
    overrides: Overrides = field(default_factory=dict)


@dataclass
class RunConfig:
    """One run of a block; what it leaves out is the block's."""

    tag: str = ""
    method: Optional[str] = None
    scene: Optional[str] = None
    budget_s: Optional[float] = None
    overrides: Overrides = field(default_factory=dict)


@dataclass
class BlockConfig:
    """A named group of runs written to one results file (``kind: step``: the step-speed benchmark instead)."""

    name: str
    description: str
    results: str = "suite.jsonl"
    kind: Literal["runs", "step"] = "runs"
    method: Optional[str] = None
    scene: Optional[str] = None
    budget_s: Optional[float] = None
    grids: List[GridConfig] = field(default_factory=list)
    runs: List[RunConfig] = field(default_factory=list)
    rays: int = 4096  # step blocks: rays per step
    steps: int = 5  # step blocks: timed steps per method
    export_points: Optional[int] = None  # points each run's ns-export keeps (default: run_one's)


@dataclass
class SuiteConfig:
    """The whole suite: the methods compared, the smoke block, the blocks in the order they run."""

    methods: List[str]
    blocks: List[BlockConfig]
    quick: Optional[BlockConfig] = None


@dataclass
class Block:
    """A block expanded: its runs in order (``kind="step"``: the step-speed benchmark, no runs)."""

    name: str
    description: str
    runs: List[RunSpec] = field(default_factory=list)
    kind: str = "runs"
    config: Optional[BlockConfig] = None


def _frozen(overrides: Overrides) -> Tuple[Tuple[str, object], ...]:
    return tuple(sorted(overrides.items()))


def _missing(block: BlockConfig, what: str) -> NoReturn:
    raise InputError(f"block {block.name!r} has a run without a {what}", SUITE_YAML, f"give the block or the run a {what}")


def expand(block: BlockConfig, budget_s: Optional[float] = None) -> Block:
    """``block``'s runs (grids first, then runs); ``budget_s`` replaces the block's budget (command-line flag)."""
    budget = budget_s if budget_s is not None else block.budget_s
    runs: List[RunSpec] = []
    for grid in block.grids:
        scenes = grid.scenes or ([block.scene] if block.scene else None) or _missing(block, "scene")
        budgets = grid.budgets_s or ([budget] if budget is not None else None) or _missing(block, "budget")
        runs += [RunSpec(m, s, float(b), _frozen(grid.overrides), grid.tag, block.results, block.export_points) for b in budgets for s in scenes for m in grid.methods]
    for run in block.runs:
        method = run.method or block.method or _missing(block, "method")
        scene = run.scene or block.scene or _missing(block, "scene")
        seconds = run.budget_s if run.budget_s is not None else budget
        if seconds is None:
            _missing(block, "budget")
        runs.append(RunSpec(method, scene, float(seconds), _frozen(run.overrides), run.tag, block.results, block.export_points))
    described = block.description.format(budget_s=budget) if budget is not None else block.description
    return Block(block.name, described, runs, block.kind, block)


@functools.lru_cache(maxsize=None)
def load_suite(path: Path = SUITE_YAML) -> SuiteConfig:
    """The suite YAML (read once per process and path)."""
    return load(SuiteConfig, path)


def blocks(quick: bool = False, budgets: Optional[Dict[str, float]] = None, suite: Optional[SuiteConfig] = None) -> List[Block]:
    """The suite's blocks in the order they run (``quick``: the smoke block only); ``budgets`` replaces the budget
    of the blocks it names (``{"coverage": 60}``)."""
    suite = suite or load_suite()
    budgets = budgets or {}
    if quick:
        return [expand(suite.quick)] if suite.quick else []
    return [expand(block, budgets.get(block.name)) for block in suite.blocks]


def block_budget(name: str, suite: Optional[SuiteConfig] = None) -> Optional[float]:
    """The budget ``name``'s block has in the YAML (the default of ``--coverage-budget`` and friends)."""
    suite = suite or load_suite()
    return next((b.budget_s for b in suite.blocks if b.name == name), None)


def tags_of(block_name: str, suite: Optional[SuiteConfig] = None) -> List[str]:
    """The tags of a block's runs, in the YAML's order (the report orders the ablation table by them)."""
    return [spec.tag for spec in next((b for b in blocks(suite=suite) if b.name == block_name), Block("", "")).runs]


def methods(suite: Optional[SuiteConfig] = None) -> Tuple[str, ...]:
    """The methods compared, in the order tables and plots list them."""
    return tuple((suite or load_suite()).methods)
