"""Camera poses by SfM, retried until the poses are the capture: :func:`run_sfm` and its log of attempts.

Each strategy of :func:`tomato_nerf.capture.sfm_steps.strategies` maps the frames; the largest model goes through
the checks of :mod:`tomato_nerf.capture.pose_checks` (repetitive texture can give a wrong model with a good
reprojection error), and when every attempt fails the run stops with an InputError naming the problem. A model
that passes is held against the matched pairs (:mod:`tomato_nerf.capture.view_graph`): when look-alike views of a
repetitive scene were matched, those pairs are dropped and the rest mapped twice, and the two mappings must agree;
with a near background the matches are mapped again with a stricter point filter. Every step is one
:class:`Attempt` in the order it ran; the chosen model's is flagged ``kept``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from tomato_nerf.capture.camera_set import (
    AGREE_POSITION_FRACTION, AGREE_ROTATION_DEG, MIN_AGREEMENT, CameraSet, pose_agreement,
)
from tomato_nerf.capture.pose_checks import PoseCheckReport, check_poses
from tomato_nerf.capture.sfm_steps import (
    STRICT_MAX_REPROJ_PX, SfmOptions, colmap_log, largest, map_again, run_strategy, strategies,
)
from tomato_nerf.capture.view_graph import ViewGraphReport, contradicted_pairs, drop_pairs
from tomato_nerf.errors import InputError
from tomato_nerf.progress import CONSOLE


@dataclass(frozen=True)
class Attempt:
    """One step :func:`run_sfm` ran: a mapping and its outcome, or a comparison of two mappings."""

    what: str
    """The strategy or the re-map, e.g. ``default exhaustive``, ``repeat: mapped again (mapper seed 2)``."""
    outcome: str
    """Registered views, reprojection error and pose checks; why the model was refused; or the agreement found."""
    kept: bool = False
    """Its model is the one :func:`run_sfm` returned."""
    model: bool = True
    """False: a comparison of two mappings (repeatability, look-alike agreement), no model of its own."""
    notes: Tuple[str, ...] = ()
    """What followed on its model: the view graph, the photos left out."""

    @property
    def text(self) -> str:
        """``what: outcome; note; ...`` (the log line)."""
        return "; ".join([f"{self.what}: {self.outcome}", *self.notes])

    def line(self) -> str:
        """:attr:`text` with a model marked ``(kept)`` or ``(not kept)`` (process_data.json and the summary)."""
        return self.text + ((" (kept)" if self.kept else " (not kept)") if self.model else "")


@dataclass(frozen=True)
class SfmInputs:
    """What every attempt maps and checks, and the path its errors name."""

    image_dir: Path
    names: Sequence[str]
    """The frames in capture order."""
    work_dir: Path
    """Holds database.db and the models of the last mapping."""
    is_video: bool
    options: SfmOptions
    source: Path
    """The user's input (named in InputErrors)."""

    @property
    def need(self) -> int:
        """Fewest registered views a model needs (``min_registered_fraction``, at least 3)."""
        return max(3, int(np.ceil(self.options.min_registered_fraction * len(self.names))))

    def map_again(self, seed: int, strict: bool) -> Dict[int, Any]:
        return map_again(self.image_dir, self.names, self.work_dir, self.options, seed, strict)

    def check(self, model: Any) -> PoseCheckReport:
        return check_poses(model, self.is_video, self.names)


@dataclass
class Candidate:
    """A model that passed its checks, and the index of its attempt in the log."""

    reconstruction: Any
    report: PoseCheckReport
    attempt: int


@dataclass
class SfmResult:
    """The chosen reconstruction and how it went."""

    reconstruction: "pycolmap.Reconstruction"  # noqa: F821
    num_images: int
    num_models: int
    checks: PoseCheckReport = field(default_factory=PoseCheckReport)
    """The pose checks of the chosen model (empty with --no-pose-checks)."""
    attempts: List[Attempt] = field(default_factory=list)
    """Every step that ran, in order; the chosen model's is ``kept``."""
    view_graph: Optional[ViewGraphReport] = None
    """The matched pairs the first passing model contradicted (look-alike views; None with --no-pose-checks)."""

    @property
    def num_registered(self) -> int:
        return self.reconstruction.num_reg_images()

    @property
    def mean_reprojection_error(self) -> float:
        return float(self.reconstruction.compute_mean_reprojection_error())


NEAR_BACKGROUND_FRACTION = 0.03
"""Above this :func:`near_background_fraction` the model shows a near background (greenhouse captures measure
0.086-0.52, orbits before a background at infinity 0.00)."""
LOOKALIKE_AGREE_ROTATION_DEG = 0.5
LOOKALIKE_AGREE_POSITION_FRACTION = 0.005
"""With look-alike views the two mappings must agree within half the accuracy asked of the poses (1 deg, 1 %): they
share the matches, so they can share an error too."""
LOOKALIKE_MAPPINGS = (("4 px point filter", False, 0), (f"{STRICT_MAX_REPROJ_PX:g} px point filter", True, 1))
"""The two mappings of a look-alike capture's remaining pairs: (label, strict point filter, mapper seed offset)."""
CHECK_ADVICE = {
    "centre_span": "repetitive texture (tiles, panes, pipes, look-alike plants) fooled the feature matcher",
    "common_region": "the views were matched to the wrong places (repetitive texture?) or the capture does not circle one subject",
    "smooth_motion": "frames were matched to the wrong places (repetitive texture, motion blur or a cut in the video)",
    "central_points": "the views share almost no structure where they look (a bare or repetitive subject)",
}


def near_background_fraction(reconstruction) -> float:
    """Fraction of the points seen in >= 3 views that lie 1.2-10 orbit radii from the orbit's axis."""
    from tomato_nerf.capture.sfm_masks import orbit_frame, radial_distance

    centres = np.array([image.projection_center() for image in reconstruction.images.values() if image.has_pose])
    points = [p.xyz for p in reconstruction.points3D.values() if p.track.length() >= 3]
    if len(centres) < 3 or not points:
        return 0.0
    rho = radial_distance(np.array(points), *orbit_frame(centres))
    return float(np.mean((rho > 1.2) & (rho < 10.0)))


def run_sfm(
    image_dir: Path,
    names: Sequence[str],
    work_dir: Path,
    is_video: bool,
    options: Optional[SfmOptions] = None,
    source: Optional[Path] = None,
) -> SfmResult:
    """Solve the poses of ``image_dir/<names>``: the attempts of :func:`strategies` in turn until one registers
    ``min_registered_fraction`` of the images with poses that pass :mod:`tomato_nerf.capture.pose_checks`
    (each attempt logged); InputError (naming ``source``) when none does: the failed check of the first
    attempt that registered enough images, else the first attempt's registration problem. The passing model's
    contradicted pairs decide what follows: look-alike views (:func:`_remap_without_lookalikes`), else with a near
    background the strict re-map (:func:`_refine_near_background`)."""
    import pycolmap

    options = options or SfmOptions()
    work_dir.mkdir(parents=True, exist_ok=True)
    run = SfmInputs(image_dir, names, work_dir, is_video, options, source or image_dir)
    plan = strategies(names, is_video, options if options.pose_checks else replace(options, retries=False))
    log: List[Attempt] = []
    first_report: Optional[PoseCheckReport] = None
    first_problem: Optional[str] = None
    lookalike_problem: Optional[str] = None
    for index, strategy in enumerate(plan):
        pycolmap.set_random_seed(options.seed)
        with colmap_log(options.verbose):
            models = run_strategy(strategy, image_dir, names, work_dir, options, reuse_features=index > 0)
        problem = _registration_problem(models, len(names), run.need)
        if problem is not None:
            first_problem = first_problem or problem
            log.append(Attempt(strategy.name, problem))
            CONSOLE.log(f"[yellow]SfM attempt {index + 1} ({strategy.name}): {problem}[/yellow]")
            continue
        best = largest(models)
        report = run.check(best) if options.pose_checks else PoseCheckReport()
        first_report = first_report or report
        outcome = _outcome(best, len(names), report)
        log.append(Attempt(strategy.name, outcome))
        colour = "green" if report.passed else "yellow"
        CONSOLE.log(f"[{colour}]SfM attempt {index + 1} ({strategy.name}): {outcome}[/{colour}]")
        if not report.passed:
            continue
        chosen = Candidate(best, report, len(log) - 1)
        graph = None
        if options.pose_checks:
            graph = contradicted_pairs(work_dir / "database.db", best)
            _note(log, chosen.attempt, f"view graph: {graph.summary()}")
            if graph.lookalike:
                remapped = _remap_without_lookalikes(run, graph, log)
                if isinstance(remapped, str):
                    lookalike_problem = lookalike_problem or remapped
                    continue
                chosen = remapped
            elif options.refine_near_background and near_background_fraction(best) >= NEAR_BACKGROUND_FRACTION:
                chosen = _refine_near_background(run, chosen, log, strategy.strict)
        _leave_out_off_path(run, chosen, log)
        log[chosen.attempt] = replace(log[chosen.attempt], kept=True)
        return SfmResult(reconstruction=chosen.reconstruction, num_images=len(names), num_models=len(models),
                         checks=chosen.report, attempts=log, view_graph=graph)
    if lookalike_problem is not None:
        raise InputError(
            f"SfM poses are not determined: {lookalike_problem}, also after {len(plan) - 1} retries", path=run.source,
            fix="film closer so the plant fills most of the frame, with more overlap, or put non-repeating texture "
            "(a patterned cloth, newspaper) around the pot; --no-pose-checks keeps the first poses anyway",
        )
    failure = first_report.first_failure if first_report is not None else None
    if failure is None:  # no attempt registered enough images
        raise InputError(
            first_problem, path=run.source,
            fix="film slower / closer, keep more frames (smaller --every) or use sharper images",
        )
    raise InputError(
        f"SfM poses are not the capture ({failure.message}; {CHECK_ADVICE[failure.name]}), "
        f"also after {len(plan) - 1} retries ({', '.join(s.name for s in plan[1:]) or 'none'})",
        path=run.source,
        fix="film closer so the plant fills most of the frame, put non-repeating texture (a patterned cloth, "
        "newspaper) around the pot, or mask the neighbours out (--masks); --no-pose-checks keeps these poses anyway",
    )


def _note(log: List[Attempt], index: int, note: str) -> None:
    """Add ``note`` to the attempt at ``index`` (what followed on its model)."""
    log[index] = replace(log[index], notes=log[index].notes + (note,))


def _outcome(model, total: int, report: PoseCheckReport) -> str:
    """One log line of an attempt's model: registered views, reprojection error, the checks."""
    return f"{model.num_reg_images()}/{total} registered, {model.compute_mean_reprojection_error():.2f} px, {report.summary()}"


def _registration_problem(models: Dict[int, object], total: int, need: int) -> Optional[str]:
    """None when the largest model has ``need`` images, else what went wrong."""
    best = largest(models)
    registered = best.num_reg_images() if best is not None else 0
    if registered >= need:
        return None
    if registered == 0:
        why = "no two images share enough features"
    elif len(models) > 1:
        why = f"the views split into {len(models)} separate models"
    else:
        why = "the other images share too few features with them"
    return f"{registered} of {total} images registered ({why}); the capture needs more overlap"


def _refine_near_background(run: SfmInputs, first: Candidate, log: List[Attempt], strict: bool = False) -> Candidate:
    """Map the database's matches again with the :data:`STRICT_MAX_REPROJ_PX` point filter (more accurate with a near
    background, worse before one at infinity); keep that model when it registers as many views and passes the
    checks. Up to ``strict_remap_tries`` mapper seeds; when none passes, ``first`` is kept only if it is repeatable
    (:func:`_check_repeatable`; ``strict``: its attempt's point filter)."""
    options, names = run.options, run.names
    for attempt in range(max(1, options.strict_remap_tries)):
        seed = options.seed + attempt
        refined = largest(run.map_again(seed, strict=True))
        if refined is None:
            continue
        refined_report = run.check(refined)
        outcome = _outcome(refined, len(names), refined_report)
        keep = refined_report.passed and refined.num_reg_images() >= first.reconstruction.num_reg_images()
        log.append(Attempt(f"near background: mapped again with a {STRICT_MAX_REPROJ_PX:g} px point filter (mapper seed {seed})", outcome))
        CONSOLE.log(f"SfM near background: re-mapped with a {STRICT_MAX_REPROJ_PX:g} px point filter (seed {seed}): {outcome}" + ("" if keep else " -- not kept"))
        if keep:
            return Candidate(refined, refined_report, len(log) - 1)
    _check_repeatable(run, first.reconstruction, log, strict)
    return first


def _check_repeatable(run: SfmInputs, best, log: List[Attempt], strict: bool) -> None:
    """The first model, kept when no strict re-map passed, must be what its matches determine: mapped again with
    another mapper seed (same matches and filter), at least :data:`MIN_AGREEMENT` of the views must agree
    (:func:`pose_agreement`), else InputError."""
    options, names = run.options, run.names
    seed = options.seed + max(1, options.strict_remap_tries)
    again = largest(run.map_again(seed, strict))
    share, views = (0.0, 0) if again is None else pose_agreement(
        CameraSet.from_reconstruction(best, names), CameraSet.from_reconstruction(again, names))
    attempt = Attempt(f"repeat: mapped again (mapper seed {seed})",
                      f"{share:.0%} of {views} common views agree within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%}",
                      model=False)
    log.append(attempt)
    CONSOLE.log(f"SfM {attempt.text}")
    if share < MIN_AGREEMENT:
        raise InputError(
            f"SfM poses are not repeatable: two mappings of the same matches disagree ({share:.0%} of {views} views "
            f"within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%} of the orbit radius, "
            f"{MIN_AGREEMENT:.0%} needed)",
            path=run.source,
            fix="the capture constrains the cameras too weakly: film closer with more overlap, or put non-repeating "
            "texture (a patterned cloth, newspaper) around the pot; --no-pose-checks keeps these poses anyway",
        )


def _remap_without_lookalikes(run: SfmInputs, graph: ViewGraphReport, log: List[Attempt]) -> Union[Candidate, str]:
    """Drop the pairs the model contradicts (:mod:`tomato_nerf.capture.view_graph`) and map the rest twice, with the
    4 px and the 2 px point filter and different mapper seeds. Both must register ``run.need`` views, pass the
    checks and agree (:func:`pose_agreement`) within :data:`LOOKALIKE_AGREE_ROTATION_DEG` and
    :data:`LOOKALIKE_AGREE_POSITION_FRACTION`, else the problem (a line; the next strategy runs): with look-alike
    views the matches that are left may not pin the poses down. The 2 px model is kept (the more accurate one
    where both agree)."""
    options, names = run.options, run.names
    drop_pairs(run.work_dir / "database.db", graph.contradicted)
    kept: List[Candidate] = []
    for label, strict, seed_offset in LOOKALIKE_MAPPINGS:
        seed = options.seed + seed_offset
        models = run.map_again(seed, strict)
        problem = _registration_problem(models, len(names), run.need)
        model = largest(models) if problem is None else None
        report = run.check(model) if model is not None else None
        attempt = Attempt(f"look-alike views: {len(graph.contradicted)} contradicted pairs dropped, mapped again "
                          f"({label}, mapper seed {seed})", problem or _outcome(model, len(names), report))
        log.append(attempt)
        CONSOLE.log(f"SfM {attempt.text}")
        if model is None or not report.passed:
            return (f"{graph.summary()} (look-alike views of repetitive structure), and without them the model "
                    f"{'registers too few views' if model is None else 'fails the check ' + report.summary()}")
        kept.append(Candidate(model, report, len(log) - 1))
    first, second = kept
    cameras = CameraSet.from_reconstruction(first.reconstruction, names), CameraSet.from_reconstruction(second.reconstruction, names)
    loose, _ = pose_agreement(*cameras)
    share, views = pose_agreement(*cameras, LOOKALIKE_AGREE_ROTATION_DEG, LOOKALIKE_AGREE_POSITION_FRACTION)
    agreement = Attempt(
        "look-alike views",
        f"the two mappings agree on {share:.0%} of {views} views within {LOOKALIKE_AGREE_ROTATION_DEG:g} deg "
        f"and {LOOKALIKE_AGREE_POSITION_FRACTION:.1%} ({loose:.0%} within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%})",
        model=False,
    )
    log.append(agreement)
    CONSOLE.log(f"SfM {agreement.text}")
    if share < MIN_AGREEMENT:
        return (f"{graph.summary()} (look-alike views of repetitive structure), and without them two mappings disagree "
                f"({share:.0%} of {views} views within {LOOKALIKE_AGREE_ROTATION_DEG:g} deg and "
                f"{LOOKALIKE_AGREE_POSITION_FRACTION:.1%} of the orbit radius, {MIN_AGREEMENT:.0%} needed)")
    return second


def _leave_out_off_path(run: SfmInputs, chosen: Candidate, log: List[Attempt]) -> None:
    """Deregister the frames the checks do not trust (:attr:`PoseCheckReport.off_path`: photos beyond a break at the
    ends of the path, e.g. views registered onto a look-alike plant), noted on the chosen model's attempt;
    InputError when fewer than ``run.need`` are left."""
    names, model = run.names, chosen.reconstruction
    dropped = {names[index] for index in chosen.report.off_path}
    if not dropped:
        return
    for image in model.images.values():
        if image.name in dropped and image.has_pose:
            model.deregister_frame(image.frame_id)
    line = (f"left out {len(dropped)} photos whose poses break off the path at its ends ({', '.join(sorted(dropped))}; "
            f"a repetitive scene can register a view onto a look-alike): {model.num_reg_images()}/{len(names)} registered")
    _note(log, chosen.attempt, line)
    CONSOLE.log(f"[yellow]SfM: {line}[/yellow]")
    if model.num_reg_images() < run.need:
        raise InputError(
            f"SfM poses are not the capture: {len(dropped)} photos at the ends of the path break off the orbit the "
            f"others follow, leaving {model.num_reg_images()} of {len(names)} ({run.need} needed)",
            path=run.source,
            fix="name the photos in the order they were taken, film closer with more overlap, or put non-repeating "
            "texture (a patterned cloth, newspaper) around the pot",
        )
