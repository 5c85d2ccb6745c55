"""The README's results block: tables and the sentences around them, each number quoted from a row."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

from benchmarks.rows import COMMANDS, SCALES, budget_of, cloud, cores_of, count_word, fmt, load_span, metric, same_setting, side_by_side, started_together, status
from benchmarks.suite import RESULTS
from benchmarks.tables import coverage_matrix, profile_shares, runs_table, step_table, targets


def readme_section(
    equal: Sequence[dict], long_rows: Sequence[dict], steps: Sequence[dict], coverage: Sequence[dict] = (),
    ablation: Sequence[dict] = (), multiscale: Sequence[dict] = (), background: Sequence[dict] = (),
) -> str:
    """The README's results: step speed, the 10/30-minute tables on synth-tomato-128, the Pareto plot, coverage."""
    cores = cores_of(list(steps) + list(equal) + list(long_rows))
    lines = [f"Measured on this repository's {cores}-core CPU machine; every number is from `benchmarks/results/*.jsonl` "
             "(full tables, ablation and citrus study: [docs/benchmarks.md](docs/benchmarks.md)).", ""]
    lines += ["**One training step** (`python -m benchmarks.step_speed --scene synth-tomato-128 --rays 4096`):", "", step_table(steps), ""]
    _, shares = profile_shares(RESULTS)
    if shares:
        grid = sum(v for k, v in shares if k.startswith("aten::grid_sampler"))
        lines += [f"Where a fast step's time goes (`python -m benchmarks.profile_step --scene synth-tomato-128 --threads 1`): "
                  f"{grid:.0f} % in `grid_sample` (forward + backward) over the dense grid levels of the proposal network and the field; see docs/benchmarks.md.", ""]
    rows = [r for r in list(equal) + list(long_rows) if r["scene"] == "synth-tomato-128"]
    if rows:
        lines += ["**Equal wall-clock budgets on synth-tomato-128** (`python -m benchmarks --blocks equal-10min long --parallel 2`):", ""]
        lines += [runs_table(rows), ""]
        lines += [shared_machine(rows, long_rows, cores), ""]
        check = targets(equal)
        if check:
            lines += [check, ""]
    lines += ["![Pareto: accuracy vs training time, synth-tomato-128](docs/figures/pareto_synth-tomato-128.png)", ""]
    lines += [pareto_caption(rows + [r for r in coverage if r["scene"] == "synth-tomato-128"]), ""]
    if coverage:
        lines += [f"**Every method on every scene**, {budget_of(coverage)} s each "
                  f"(`{COMMANDS['coverage.jsonl'].format(budget=budget_of(coverage))}`): test PSNR 1x in dB "
                  "(iterations), and C2C mean to the true surface where there is one; why some cells were not run: Notes in "
                  "docs/benchmarks.md.", "", coverage_matrix(coverage, rows), ""]
    if background:
        lines += background_section(background)
    lines += [which_preset(rows, steps, [r for r in long_rows if r["scene"] == "fern"], coverage, multiscale) + coverage_sentence(coverage)
              + multiscale_clause(list(ablation) + list(multiscale)) + exponent_clause(multiscale)]
    return "\n".join(lines)


def shared_machine(rows: Sequence[dict], long_rows: Sequence[dict], cores: str) -> str:
    """The load behind the equal-budget table, and which long runs shared the machine (all from the rows)."""
    text = f"The machine was shared with other jobs (load average {load_span(rows)} at the start of these runs)"
    if len(long_rows) > 2 and all(started_together(long_rows[0], r) for r in long_rows):
        here = [r for r in long_rows if r in rows]
        others = sorted({r["scene"] for r in long_rows if r not in rows})
        text += (f", and the {count_word(len(long_rows))} {long_rows[0]['budget_s'] / 60:g}-minute runs (these {count_word(len(here))} "
                 f"and the {' and '.join(others)} {'pair' if len(long_rows) - len(here) == 2 else 'runs'}) ran at the same time, so each "
                 f"got a small share of the {cores} cores")
    return text + ": compare methods within a budget, not across budgets (details: docs/benchmarks.md, Notes)."


def pareto_caption(rows: Sequence[dict]) -> str:
    """What the plot's labels are, and the spread of machine load behind its points."""
    loads = [r["load_average_at_start"] for r in rows if r.get("load_average_at_start") is not None]
    if not loads:
        return "Each point is labelled with the iterations its run did."
    return (f"Each point is labelled with the iterations its run did. The load average at the start of these runs went from "
            f"{min(loads):.1f} to {max(loads):.1f} on the {cores_of(rows)} cores, so a budget bought a different number of iterations in "
            "different runs: read the labels beside the times.")


def coverage_sentence(rows: Sequence[dict]) -> str:
    """Which method had the best test PSNR on each coverage scene (from the matrix above)."""
    winners = []
    for scene in sorted({r["scene"] for r in rows}):
        ok = [r for r in rows if r["scene"] == scene and status(r).startswith("ok") and metric(r, "psnr") is not None]
        if ok:
            top = max(ok, key=lambda r: metric(r, "psnr"))
            winners.append(f"{scene}: `{top['method']}` ({metric(top, 'psnr'):.1f} dB)")
    if not winners:
        return ""
    return f" At {budget_of(rows)} s the best test PSNR was: " + "; ".join(winners) + "."


def which_preset(
    rows: Sequence[dict], steps: Sequence[dict], fern: Sequence[dict] = (), coverage: Sequence[dict] = (), again: Sequence[dict] = ()
) -> str:
    """One paragraph: which preset to pick when, with the numbers it rests on (all from the rows above); ``again``:
    other runs of the presets on the same scene (e.g. the multiscale block's), quoted beside a busier run at the same budget."""

    def best(method: str) -> Optional[dict]:
        mine = [r for r in rows if r["method"] == method and status(r).startswith("ok") and metric(r, "psnr") is not None]
        return max(mine, key=lambda r: r["budget_s"]) if mine else None

    def said(row: Optional[dict]) -> str:
        if row is None:
            return "not measured yet"
        c = "" if cloud(row, "mean") is None else f", C2C mean {cloud(row, 'mean'):.1f} mm"
        return f"{metric(row, 'psnr'):.1f} dB{c} after {row['budget_s'] / 60:g} min ({row.get('iterations')} iterations)"

    fast, default, peer = best("tomato-nerf-fast"), best("tomato-nerf"), best("nerfacto")
    quieter = "" if fast is None else quieter_run(fast, again, [r["method"] for r in rows if r is not fast and started_together(r, fast)])
    step_rows = [r for r in steps if r.get("scene") == "synth-tomato-128"]
    ratio, cost = "", ""
    if step_rows:
        stamp = max(r["time"] for r in step_rows)
        by = {r["method"]: r["median_step_s"] for r in step_rows if r["time"] == stamp}
        if "nerfacto" in by and "tomato-nerf-fast" in by:
            ratio = f" (one step x{by['nerfacto'] / by['tomato-nerf-fast']:.1f} faster than nerfacto's)"
        if "tomato-nerf" in by and "tomato-nerf-fast" in by:
            cost = f"per step it costs {by['tomato-nerf'] / by['tomato-nerf-fast']:.1f}x the fast preset, "
    return (
        "**Which preset when.** On a CPU, pick `tomato-nerf-fast` when you have minutes"
        f"{ratio}: {said(fast)}{quieter}. `tomato-nerf` (the paper's default) is for long runs or a GPU: {said(default)}"
        f"{level_with_fast(fast, default)}; {cost}so at short budgets the fast preset is ahead. `tomato-nerf-big` is meant for a GPU (8192 rays, 16-level 2^19 tables); on a CPU it "
        f"does few iterations per minute. nerfstudio's `nerfacto` is not usable on a CPU: {said(peer)}. "
        "`tiny-nerf` is the citrus study's plain NeRF, kept for that comparison."
        + fern_sentence(fern, coverage)
    )


def quieter_run(row: dict, again: Sequence[dict], partners: Sequence[str] = ()) -> str:
    """The same preset, scene and budget run again on a less loaded machine: what those iterations bought.
    ``partners``: the methods that trained beside ``row``."""
    same = [r for r in again if same_setting(r, row) and not r.get("overrides") and status(r).startswith("ok") and metric(r, "psnr") is not None
            and (r.get("load_average_at_start") or 0) < (row.get("load_average_at_start") or 0)]
    if not same:
        return ""
    other = max(same, key=lambda r: r.get("iterations") or 0)  # the load at the start alone misses partners started with it
    c2c = "" if cloud(other, "mean") is None else f", C2C mean {cloud(other, 'mean'):.1f} mm"
    beside = f" with {', '.join(partners)} beside it" if partners else ""
    return (f"{beside} (load average {row['load_average_at_start']:.1f}); on a quieter machine (load "
            f"{other['load_average_at_start']:.1f}) the same {row['budget_s'] / 60:g} minutes bought {other.get('iterations')} iterations: "
            f"{metric(other, 'psnr'):.1f} dB{c2c}")


def level_with_fast(fast: Optional[dict], default: Optional[dict]) -> str:
    """', level with the fast preset after 33% of that time' when the rows say so (within 0.5 dB)."""
    if fast is None or default is None or fast["budget_s"] >= default["budget_s"]:
        return ""
    if abs(metric(fast, "psnr") - metric(default, "psnr")) >= 0.5:
        return ""
    return f", level with the fast preset after {fast['budget_s'] / default['budget_s']:.0%} of that time on this CPU"


def fern_sentence(fern: Sequence[dict], coverage: Sequence[dict] = ()) -> str:
    """What the 30-minute fern pair says about scenes without masks (the plant box is the method's main lever)."""
    by = {r["method"]: r for r in fern if status(r).startswith("ok") and metric(r, "psnr") is not None}
    if "tomato-nerf" not in by or "nerfacto" not in by:
        return ""
    ours, peer = by["tomato-nerf"], by["nerfacto"]
    verdict = "ahead of" if metric(ours, "psnr") > metric(peer, "psnr") else "not ahead of"
    return (
        f" On fern (no masks: scene contraction instead of a plant box), `tomato-nerf` is {verdict} nerfacto after 30 min "
        f"({metric(ours, 'psnr'):.1f} vs {metric(peer, 'psnr'):.1f} dB, {ours.get('iterations')} vs {peer.get('iterations')} "
        "iterations): without masks there is no plant box, and the extra iterations have not paid off on this "
        "forward-facing scene yet." + fast_fern_clause(coverage, metric(peer, "psnr"))
    )


def fast_fern_clause(coverage: Sequence[dict], peer_psnr: float) -> str:
    """The fast preset's short fern run set against nerfacto's 30-minute one, when the coverage block has it."""
    fast = [r for r in coverage if r["scene"] == "fern" and r["method"] == "tomato-nerf-fast" and status(r).startswith("ok")
            and metric(r, "psnr") is not None and not r.get("overrides")]
    if not fast:
        return ""
    row = fast[0]
    above = metric(row, "psnr") > peer_psnr
    return (f" `tomato-nerf-fast` is {'above' if above else 'below'} that nerfacto run after only {row['budget_s']:g} s "
            f"({metric(row, 'psnr'):.1f} dB, {row.get('iterations')} iterations)" + (": on fern pick the fast preset." if above else "."))


def multiscale_pair(rows: Sequence[dict]) -> Optional[Tuple[dict, dict]]:
    """(on, off): the longest side-by-side pair of a preset run and its multiscale-off twin scored at every scale."""
    pairs = []
    for off in rows:
        if off.get("overrides") != {"datamanager.multiscale": False} or metric(off, "psnr", "4x") is None:
            continue
        for on in rows:
            if not on.get("overrides") and on.get("multiscale") and metric(on, "psnr", "4x") is not None and side_by_side(on, off):
                pairs.append((on, off))
    return max(pairs, key=lambda pair: pair[0]["budget_s"], default=None)


def multiscale_clause(rows: Sequence[dict]) -> str:
    """The multiscale trade for the README, from the longest like-for-like pair (see multiscale_pair)."""
    pair = multiscale_pair(rows)
    if pair is None:
        return ""
    on, off = pair
    c2c = ""
    if cloud(on, "mean") is not None and cloud(off, "mean") is not None:
        c2c = f", C2C mean {cloud(off, 'mean'):.1f} vs {cloud(on, 'mean'):.1f} mm"
    coarse = "; ".join(f"1/{s[:-1]}: {metric(off, 'psnr', s):.1f} vs {metric(on, 'psnr', s):.1f} dB" for s in ("4x", "8x"))
    return (f" **Multiscale training** (on in every preset) is a trade: with `--pipeline.datamanager.multiscale False` "
            f"{on['method']} scored {'better' if metric(off, 'psnr') > metric(on, 'psnr') else 'no better'} at full resolution "
            f"after {on['budget_s'] / 60:g} min side by side on {on['scene']} "
            f"({metric(off, 'psnr'):.1f} vs {metric(on, 'psnr'):.1f} dB at 1x{c2c}) and worse when rendered smaller ({coarse}). "
            "Turn it off when you need only full-resolution views and the point cloud; keep it for the viewer, thumbnails "
            "and far views.")


def exponent_clause(rows: Sequence[dict]) -> str:
    """The scale-loss-weight trade for the README: runs with ``datamanager.scale_loss_exponent`` set, beside a preset run."""
    def per_scale(row: dict) -> str:
        return " / ".join(f"{metric(row, 'psnr', s):.1f}" for s in SCALES)

    tried = [r for r in rows if set(r.get("overrides") or {}) == {"datamanager.scale_loss_exponent"} and metric(r, "psnr", "8x") is not None]
    if not tried:
        return ""
    presets = [r for r in rows if not r.get("overrides") and r.get("multiscale") and metric(r, "psnr", "8x") is not None
               and any(side_by_side(r, t) for t in tried)]
    if not presets:
        return ""
    preset = presets[0]
    beside = [r for r in tried if side_by_side(r, preset)]
    described = "; ".join(f"p = {r['overrides']['datamanager.scale_loss_exponent']:g}: {per_scale(r)} dB, C2C mean {fmt(cloud(r, 'mean'), 1)} mm"
                          for r in sorted(beside, key=lambda r: r["overrides"]["datamanager.scale_loss_exponent"]))
    return (" In between, `--pipeline.datamanager.scale-loss-exponent p` sets the loss weight s^p of a pixel at scale s "
            f"(2 = Mip-NeRF's area weighting, the default; 0 = every pixel alike). Side by side for {preset['budget_s'] / 60:g} min "
            f"({preset.get('iterations')} iterations), PSNR at 1x / 1/2 / 1/4 / 1/8: p = 2: {per_scale(preset)} dB, C2C mean "
            f"{fmt(cloud(preset, 'mean'), 1)} mm; {described}.")


def background_section(rows: Sequence[dict]) -> list:
    """The near-background block: its table (full image, plant and background PSNR side by side) and the sentence
    that compares the data's choice with the direction-only background, the backdrop at infinity and nerfacto."""
    tagged = {r.get("tag"): r for r in rows if status(r).startswith("ok")}
    lines = [f"**A background with parallax** (floor, walls 2.4-3.7 m away, five neighbouring plants; "
             f"`{COMMANDS['background.jsonl']}`): the same plant and cameras before a backdrop at infinity and before a "
             "near background, 10 minutes each, one run at a time:", "", runs_table(list(rows)), ""]
    near, far, forced, peer = (tagged.get(t) for t in ("near-auto", "infinity-auto", "near-direction", "near-nerfacto"))
    if near and far:
        sentence = (f"Background model the scene model chose: {chosen(near)} on the near scene, {chosen(far)} at infinity. "
                    f"Near: {fmt(metric(near, 'psnr'))} dB full image "
                    f"({fmt(metric(near, 'psnr_plant'))} plant, {fmt(metric(near, 'psnr_background'))} background), C2C mean "
                    f"{fmt(cloud(near, 'mean'))} mm, {near.get('iterations')} iterations; at infinity: "
                    f"{fmt(metric(far, 'psnr'))} dB ({fmt(metric(far, 'psnr_plant'))} plant), {fmt(cloud(far, 'mean'))} mm, "
                    f"{far.get('iterations')} iterations.")
        if forced:
            sentence += (f" Forcing the direction-only background on the near scene gives {fmt(metric(forced, 'psnr'))} dB "
                         f"({fmt(metric(forced, 'psnr_plant'))} plant, {fmt(metric(forced, 'psnr_background'))} background), "
                         f"{fmt(cloud(forced, 'mean'))} mm.")
        if peer:
            sentence += (f" nerfacto at the same budget: {fmt(metric(peer, 'psnr'))} dB "
                         f"({fmt(metric(peer, 'psnr_plant'))} plant), {peer.get('iterations')} iterations.")
        lines += [sentence, ""]
    return lines


def chosen(row: dict) -> str:
    """The background model a run's scene model chose (rows from before it was recorded: see the run's log)."""
    recorded = row.get("scene_background")
    return recorded["model"] if recorded else "(not in the row: its log in .cache/bench_logs says)"
