"""Fruit sized on a density field (traits.field_probe) against densities whose skin is known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tomato_nerf.traits.field_probe import refine_spheroid, skin_points
from tomato_nerf.traits.options import FieldProbeOptions
from tomato_nerf.traits.spheroid import Spheroid


def _ball_density(centre, a, c, sigma):
    """sigma inside the spheroid (equatorial a, polar c), 0 outside."""
    centre = np.asarray(centre, dtype=np.float64)

    def density(points):
        q = (points - centre) / np.array([a, a, c])
        return np.where(np.linalg.norm(q, axis=1) < 1.0, sigma, 0.0)

    return density


def _start(centre, a, c):
    return Spheroid(np.asarray(centre, dtype=np.float64), a, c, 0.0)


def test_the_skin_lies_where_a_head_on_ray_has_lost_the_chosen_share_of_its_light():
    """A uniform ball of density sigma: C(r) = sigma (R - r) inside, so the skin is at R + log1p(-f) / sigma."""
    radius, sigma = 0.012, 200.0
    density = _ball_density([0.1, -0.2, 0.5], radius, radius, sigma)
    points, free = skin_points(density, _start([0.1, -0.2, 0.5], 0.011, 0.011))
    probe = FieldProbeOptions()
    expected = radius + math.log1p(-probe.surface_fraction) / sigma
    distances = np.linalg.norm(points - np.array([0.1, -0.2, 0.5]), axis=1)
    step = (probe.start - probe.end) * 0.011 / (probe.steps - 1)
    assert free == 1.0
    assert np.all(np.abs(distances - expected) <= step)  # the jump at the skin is spread over one step


def test_a_wrong_start_converges_to_the_fruit_and_a_cloud_fit_inside_it_is_corrected():
    """A cloud fit 10 % small and 1.5 mm off centre; the field's fruit is a sharp 30 x 26 mm spheroid."""
    centre, a, c = np.array([0.0, 0.05, 0.4]), 0.015, 0.013
    density = _ball_density(centre, a, c, 1e5)
    refined, outcome = refine_spheroid(density, _start(centre + [0.0015, 0.0, 0.0], 0.9 * a, 0.9 * c))
    assert outcome == "field"
    assert refined.equatorial_radius == pytest.approx(a, rel=0.01)
    assert refined.polar_radius == pytest.approx(c, rel=0.01)
    assert np.linalg.norm(refined.centre - centre) < 2e-4
    # the field's body 1.5 x the cloud's fruit: not this fruit (a leaf over it, a neighbour): the cloud fit stays
    refined, outcome = refine_spheroid(_ball_density(centre, 1.5 * a, 1.5 * c, 1e5), _start(centre, a, c))
    assert refined is None and outcome == "moved"


def test_a_touching_neighbour_does_not_swell_the_fruit():
    """Two 24 mm cherries side by side (touching): the lines towards the neighbour meet it first and are dropped
    or outvoted by the robust fit."""
    radius = 0.012
    first, second = _ball_density([0, 0, 0.3], radius, radius, 1e5), _ball_density([2 * radius, 0, 0.3], radius, radius, 1e5)
    refined, outcome = refine_spheroid(lambda p: first(p) + second(p), _start([0.0005, 0, 0.3], radius, radius))
    assert outcome == "field"
    assert refined.equatorial_radius == pytest.approx(radius, rel=0.03)
    assert abs(refined.centre[0]) < 0.1 * radius


@pytest.mark.parametrize("field", ["empty", "solid", "nan"])
def test_no_fruit_in_the_field_gives_none(field):
    """An empty field (never reaches the skin), one dense everywhere (blocked from the start of every line) and
    NaN densities: no fruit, no exception; the caller keeps the cloud's fit."""
    values = {"empty": 0.0, "solid": 1e6, "nan": float("nan")}[field]
    refined, outcome = refine_spheroid(lambda p: np.full(len(p), values), _start([0, 0, 0.3], 0.01, 0.01))
    assert refined is None and outcome == "hidden"


def test_fruit_of_a_shrunken_cloud_are_sized_on_the_field(tomato_scene):
    """The true surface with every fruit's points pulled 1.5 mm inwards (as head-on rays put them): measured on the
    cloud alone the diameters are too small; with the true fruit as the density, they come back."""
    from tomato_nerf.point_cloud_io import read_ply
    from tomato_nerf.traits.frame import read_scene_frame
    from tomato_nerf.traits.measure import measure_traits
    from tomato_nerf.traits.scoring import score_traits
    from tomato_nerf.traits.outputs import traits_dict

    truth = json.loads((tomato_scene / "traits_truth.json").read_text())
    scene = read_scene_frame(tomato_scene / "transforms.json")
    metres = scene.units.metres_per_unit
    cloud = read_ply(tomato_scene / "gt_points.ply")
    points, colours = np.asarray(cloud.points, dtype=np.float64), np.asarray(cloud.colors)
    centres = np.array([f["centre"] for f in truth["fruit"]]) / metres
    radii = np.array([f["radii"] for f in truth["fruit"]]) / metres
    normalised = np.linalg.norm((points[:, None, :] - centres[None]) / radii[None], axis=2)
    nearest = normalised.argmin(axis=1)
    on_fruit = normalised[np.arange(len(points)), nearest] < 1.02
    pull = 1.0 - (0.0015 / metres) / radii[nearest[on_fruit], 0]
    points[on_fruit] = centres[nearest[on_fruit]] + (points[on_fruit] - centres[nearest[on_fruit]]) * pull[:, None]

    def density(p):
        inside = (np.linalg.norm((p[:, None, :] - centres[None]) / radii[None], axis=2) < 1.0).any(axis=1)
        return np.where(inside, 1e5 * metres, 0.0)  # per cloud unit

    scores = {}
    for name, field_density in (("cloud", None), ("field", density)):
        result = measure_traits(points, colours, scene, density=field_density)
        scores[name] = score_traits(traits_dict(result, {"input": "test", "kind": "cloud", "cloud": "test"}), truth)
        assert {f.size_source for f in result.fruit} == {name}  # every fruit: the field holds them all
    assert scores["cloud"]["median_equatorial_diameter_error"] > 0.03
    assert scores["field"]["median_equatorial_diameter_error"] < 0.015
    assert scores["field"]["matched"] == scores["cloud"]["matched"]
