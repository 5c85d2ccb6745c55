"""Every measured number in README.md and the docs pages below comes from a row of ``benchmarks/results/``.

The rule, kept simple on purpose:

1. A *quoted number* is a number followed by a unit -- ``%``, ``dB``, ``mm``, ``cm``, ``m``, ``ms``, ``s``
   (``seconds``), ``min`` (``minutes``), ``h`` (``hours``), ``px``, ``°``, ``deg``, ``MiB``, ``GiB`` -- or a ratio
   written ``5.5x`` / ``x5.48``. Numbers
   joined by ``-``, ``/``, ``,``, ``to``, ``and``, ``vs`` share the unit after the last one: in ``1.2-7.4x`` and
   ``4.8 / 4.1 %`` every number is quoted.
2. Not quoted (settings and estimates, not measurements): anything in a ``code span`` or a fenced code block
   (commands, flag values, versions, sizes), a number right after a comparison sign (``<=``, ``>=``, ``<``,
   ``>``, ``≤``, ``≥``: a target or a threshold), and every number on a line marked as an estimate (it holds
   ``~`` or the word "about").
3. The row numbers: every number in every results file (``benchmarks/results/*.jsonl``, ``*.json``, ``*.txt``;
   numbers inside strings too), except the per-step training curves and the per-frame mask scores
   (``train_curve``, ``mask_ious``), which hold so many numbers that they would back almost anything by chance.
4. A quoted number q written with d decimals is backed when some row number v, converted to q's unit, rounds to
   it: ``|v| * k`` lies within half a unit of q's last digit, with k = 1 or the unit's one conversion (a
   fraction quoted as %: 100; metres as mm: 1000; seconds as min: 1/60, as h: 1/3600; seconds as ms: 1000;
   MiB as GiB: 1/1024). The sign is not compared (a range's dash reads like a minus).
5. A quoted number is checked against the results files its line names (``step_speed.jsonl``,
   ``hash_encoding_speed.json``, ...), or, when its line names none, those named anywhere in its section (the
   lines from one heading to the next). A quoted number in a section that names no results file fails: every number says where
   it comes from. (Checked against all the files at once, a number with one or two decimals would nearly always
   be found somewhere: they hold about 16 000 numbers.) A table row is one line, so a row naming its file is
   checked against that file alone.

Commentary with numbers that no row holds (experiment history, tuning notes) lives in
``benchmarks/results/notes.md``, which this test does not read.
"""

from __future__ import annotations

import bisect
import json
import re
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import pytest

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
PAGES = ["README.md", "docs/capture.md", "docs/traits.md", "docs/speed.md", "docs/methods.md", "docs/robustness.md"]
"""README.md and the docs pages written with it (docs/benchmarks.md is generated from the rows themselves)."""
SKIPPED_KEYS = {"train_curve", "mask_ious"}
README_MAX_LINES = 220

CONVERSIONS = {"%": 100.0, "mm": 1000.0, "min": 1 / 60, "minute": 1 / 60, "minutes": 1 / 60, "ms": 1000.0,
               "GiB": 1 / 1024, "h": 1 / 3600, "hour": 1 / 3600, "hours": 1 / 3600}
NUM = r"[-+−]?\d+(?:\.\d+)?"
SEP = r"\s*(?:-|–|/|,|\bto\b|\band\b|\bvs\.?)\s*"
UNIT = r"(?P<unit>%|dB|mm|cm|ms|minutes?|min|seconds?|hours?|px|°|deg|MiB|GiB|s|m|h)(?![A-Za-z0-9])"
QUOTED = re.compile(rf"(?<![\w.^=/])(?P<nums>{NUM}(?:{SEP}{NUM})*)\s?{UNIT}")
RATIO_AFTER = re.compile(rf"(?<![\w.^=/])(?P<nums>{NUM}(?:{SEP}{NUM})*)x(?![A-Za-z0-9])")
RATIO_BEFORE = re.compile(r"(?<![A-Za-z0-9])x(?P<nums>\d+(?:\.\d+)?)(?![\w.])")
NUMBER = re.compile(NUM)
COMPARISON = re.compile(r"(?:<=|>=|≤|≥|<|(?<!-)>)\s*$")  # "->" is an arrow, not a comparison
ESTIMATE = re.compile(r"~|\babout\b", re.IGNORECASE)
CODE_SPAN = re.compile(r"`[^`]*`")
LINK_TARGET = re.compile(r"\]\([^)]*\)")
FILE_NAME = re.compile(r"[A-Za-z0-9_.-]+\.(?:jsonl|json|txt)\b")


def row_numbers(value, out: List[float]) -> None:
    """Every number in a parsed JSON row (numbers inside strings too), the skipped keys left out."""
    if isinstance(value, dict):
        for key, item in value.items():
            if key not in SKIPPED_KEYS:
                row_numbers(item, out)
    elif isinstance(value, list):
        for item in value:
            row_numbers(item, out)
    elif isinstance(value, bool) or value is None:
        return
    elif isinstance(value, (int, float)):
        out.append(abs(float(value)))
    elif isinstance(value, str):
        out.extend(abs(float(n.replace("−", "-"))) for n in NUMBER.findall(value))


def results_numbers(results: Path = RESULTS) -> Dict[str, List[float]]:
    """{file name: its numbers, sorted} for every results file."""
    files: Dict[str, List[float]] = {}
    for path in sorted(results.iterdir()):
        numbers: List[float] = []
        if path.suffix == ".jsonl":
            for line in path.read_text().splitlines():
                try:
                    row_numbers(json.loads(line), numbers)
                except json.JSONDecodeError:  # a blank line, or a row still being appended by a running benchmark
                    continue
        elif path.suffix == ".json":
            row_numbers(json.loads(path.read_text()), numbers)
        elif path.suffix == ".txt":
            numbers = [abs(float(n.replace("−", "-"))) for n in NUMBER.findall(path.read_text())]
        else:
            continue
        files[path.name] = sorted(numbers)
    return files


def quoted_numbers(line: str) -> List[Tuple[str, str]]:
    """(number as written, unit) for every quoted number of one line (rule 1 and 2); [] on an estimate's line."""
    if ESTIMATE.search(CODE_SPAN.sub("", line)):
        return []
    text = LINK_TARGET.sub("]()", CODE_SPAN.sub(lambda m: " " * len(m.group()), line))
    found: List[Tuple[int, str, str]] = []
    taken = [False] * len(text)
    for pattern, unit in ((QUOTED, None), (RATIO_AFTER, "x"), (RATIO_BEFORE, "x")):
        for match in pattern.finditer(text):
            if any(taken[match.start():match.end()]):
                continue
            for i in range(match.start(), match.end()):
                taken[i] = True
            group_start = match.start("nums")
            for number in NUMBER.finditer(match.group("nums")):
                start = group_start + number.start()
                if COMPARISON.search(text[:start]):
                    continue
                found.append((start, number.group(), unit or match.group("unit")))
    return [(number, unit) for _, number, unit in sorted(found)]


def backed(number: str, unit: str, values: Sequence[float]) -> bool:
    """Rule 4: some value in the sorted ``values``, converted to ``unit``, rounds to ``number``."""
    q = abs(float(number.replace("−", "-")))
    decimals = len(number.split(".")[1]) if "." in number else 0
    tolerance = 0.5 * 10 ** -decimals + 1e-9 * max(1.0, q)
    for k in {1.0, CONVERSIONS.get(unit, 1.0)}:
        lo, hi = (q - tolerance) / k, (q + tolerance) / k
        i = bisect.bisect_left(values, lo)
        if i < len(values) and values[i] <= hi:
            return True
    return False


def unbacked(lines: Sequence[str], files: Dict[str, List[float]]) -> List[str]:
    """'line N: NUMBER UNIT (not in FILES)' for every quoted number no row backs (rule 5 picks the files)."""
    lines = list(lines)
    fenced = [False] * len(lines)
    inside = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            inside, fenced[i] = not inside, True
        else:
            fenced[i] = inside
    named = [[] if fenced[i] else list(dict.fromkeys(n for n in FILE_NAME.findall(line) if n in files))
             for i, line in enumerate(lines)]
    section_of, sections = [], [[]]
    for i, line in enumerate(lines):
        if line.startswith("#") and not fenced[i]:
            sections.append([])
        section_of.append(len(sections) - 1)
        sections[-1] += [n for n in named[i] if n not in sections[-1]]
    problems = []
    for i, line in enumerate(lines):
        if fenced[i] or line.lstrip().startswith("<!--"):
            continue
        sources = named[i] or sections[section_of[i]]
        values = sorted(v for name in sources for v in files[name])
        for number, unit in quoted_numbers(line):
            if not sources:
                problems.append(f"line {i + 1}: {number} {unit} (neither its line nor its section names a results file)")
            elif not backed(number, unit, values):
                problems.append(f"line {i + 1}: {number} {unit} (not in {', '.join(sources)})")
    return problems


@pytest.fixture(scope="module")
def files() -> Dict[str, List[float]]:
    return results_numbers()


@pytest.mark.parametrize("page", PAGES)
def test_every_number_with_a_unit_is_in_a_results_row(page, files):
    path = REPO / page
    assert path.exists(), f"{page} is missing"
    problems = unbacked(path.read_text().splitlines(), files)
    assert not problems, f"{page}: numbers no row of benchmarks/results backs:\n" + "\n".join(problems)


def test_the_readme_is_short():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"
    assert any(line.startswith("## Capture conditions") for line in lines)


def _changed(number: str, values: Sequence[float], unit: str) -> Optional[str]:
    """The same number moved by a few units of its last digit, to a value no row holds."""
    decimals = len(number.split(".")[1]) if "." in number else 0
    step = 10 ** -decimals
    for shift in range(3, 200):
        candidate = f"{abs(float(number.replace('−', '-'))) + shift * step:.{decimals}f}"
        if not backed(candidate, unit, values):
            return candidate
    return None


def test_a_number_changed_to_one_no_row_holds_fails(files):
    """Take every headline-table row of the README that names its results file, change its first quoted number
    to one that file does not hold, and the check must name that line."""
    lines = (REPO / "README.md").read_text().splitlines()
    assert not unbacked(lines, files)
    tried = 0
    for index, line in enumerate(lines):
        named = list(dict.fromkeys(name for name in FILE_NAME.findall(line) if name in files))
        quoted = quoted_numbers(line)
        if not (line.startswith("|") and named and quoted):
            continue
        number, unit = quoted[0]
        values = sorted(v for name in named for v in files[name])
        new = _changed(number, values, unit)
        assert new is not None
        # replace the number where it is quoted (outside code spans), not in a file name or a flag
        text = CODE_SPAN.sub(lambda m: "\0" * len(m.group()), line)
        at = re.search(rf"(?<![\w.]){re.escape(number)}(?![\d])", text).start()
        changed = lines[:index] + [line[:at] + new + line[at + len(number):]] + lines[index + 1:]
        problems = unbacked(changed, files)
        assert any(p.startswith(f"line {index + 1}: {new} ") for p in problems), (line, new, problems)
        tried += 1
    assert tried >= 5, "the README's headline table should name the results file of each row"


@pytest.mark.parametrize(
    "line, ok",
    [
        ("one step 5.602 s against 30.720 s (x5.48; step_speed.jsonl)", True),
        ("one step 5.602 s against 30.720 s (x5.49; step_speed.jsonl)", False),
        ("one step 5.7 s (step_speed.jsonl)", False),
        ("encoding 1.2-7.4x faster (hash_encoding_speed.json)", True),
        ("encoding 2-9x faster (hash_encoding_speed.json)", False),
        ("camera distances -0.09 / +0.17 % off (marker_scale.jsonl)", True),
        ("camera distances -0.61 / +0.73 % off (marker_scale.jsonl)", False),
        ("26.38 dB and 6.26 mm after 10 min (equal_budget.jsonl)", True),
        ("26.38 dB and 6.21 mm after 10 min (equal_budget.jsonl)", False),
        ("the demo's cloud is about 7.6 mm from the truth", True),
        ("the demo's cloud is 7.6123 mm from the truth", False),
        ("train with `--pipeline.model.depth-loss-mult 0.37` for 12345.67 s", False),
        ("train with `--budget-s 12345` (a setting)", True),
        ("the target: PSNR >= 25.37 dB, C2C <= 1.23 %", True),
        ("peak RSS 2.1 GiB (equal_budget.jsonl)", True),
    ],
)
def test_the_rule_on_single_lines(line, ok, files):
    assert (not unbacked([line], files)) == ok, unbacked([line], files)


def test_a_section_names_the_files_of_its_lines(files):
    """Rule 5: a line naming no file is checked against the files its section names, before or after it."""
    section = ["## One step", "a fast step takes {} s", "", "From `benchmarks/results/step_speed.jsonl`.", "## Next"]
    assert not unbacked([line.format("5.602") for line in section], files)
    assert unbacked([line.format("5.702") for line in section], files) == ["line 2: 5.702 s (not in step_speed.jsonl)"]
    assert unbacked(["## Next", "a fast step takes 5.602 s"], files) == [
        "line 2: 5.602 s (neither its line nor its section names a results file)"]
    assert unbacked(["F1 0.95 -> 5.702 s (step_speed.jsonl)"], files), "an arrow is not a comparison sign"
