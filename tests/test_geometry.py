"""Hull, MEC, MIC and region masks: property-based tests against brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from isci.errors import GeometryError, InputError
from isci.geometry import (
    Circle,
    check_layout,
    circle_rect_area,
    convex_hull,
    grid_points,
    hull_halfplanes,
    max_inscribed_circle,
    min_enclosing_circle,
    partition,
    points_in_polygon,
    polygon_area,
)

coord = st.floats(0.0, 5.0, allow_nan=False, allow_infinity=False)
layouts = st.lists(st.tuples(coord, coord), min_size=3, max_size=9).map(lambda p: np.array(p, dtype=float))


def _spread_ok(pts) -> bool:
    try:
        check_layout(pts)
    except GeometryError:
        return False
    h = convex_hull(pts)
    return polygon_area(h) > 1e-3 and min(np.linalg.norm(a - b) for a, b in itertools.combinations(pts, 2)) > 1e-4


@given(layouts)
@settings(max_examples=150, deadline=None)
def test_hull_matches_scipy(pts):
    assume(_spread_ok(pts))
    h = convex_hull(pts)
    ref = pts[ConvexHull(pts).vertices]
    assert polygon_area(h) > 0  # counter-clockwise
    assert polygon_area(h) == pytest.approx(ConvexHull(pts).volume, rel=1e-9)
    # same vertex set, except that the exact chain may keep a vertex that lies on one of
    # Qhull's edges to within rounding (Qhull merges such near-collinear points)
    mine = {tuple(np.round(p, 9)) for p in h}
    theirs = {tuple(np.round(p, 9)) for p in ref}
    assert theirs <= mine
    A, b = hull_halfplanes(ref[np.argsort(np.arctan2(*(ref - ref.mean(0)).T[::-1]))])
    for extra in mine - theirs:
        assert np.min(np.abs(b - A @ np.array(extra))) < 1e-9
    # every point lies inside the hull
    assert points_in_polygon(pts, h).all()


@given(layouts)
@settings(max_examples=150, deadline=None)
def test_mec_contains_all_and_is_minimal(pts):
    assume(_spread_ok(pts))
    c = min_enclosing_circle(pts)
    d = np.hypot(*(pts - c.center).T)
    assert d.max() <= c.radius * (1 + 1e-9) + 1e-12
    # no larger than any circle through two or three of the points that contains all of them
    cands = []
    for a, b in itertools.combinations(pts, 2):
        ctr = (a + b) / 2
        cands.append((ctr, np.hypot(*(a - ctr))))
    for a, b, q in itertools.combinations(pts, 3):
        M = 2 * np.array([b - a, q - a])
        if abs(np.linalg.det(M)) < 1e-9:
            continue
        rhs = np.array([b @ b - a @ a, q @ q - a @ a])
        ctr = np.linalg.solve(M, rhs)
        cands.append((ctr, np.hypot(*(a - ctr))))
    best = min(r for ctr, r in cands if np.hypot(*(pts - ctr).T).max() <= r * (1 + 1e-9) + 1e-12)
    assert c.radius <= best * (1 + 1e-9) + 1e-12
    assert c.radius >= best * (1 - 1e-9) - 1e-12  # and it is one of them


@given(layouts)
@settings(max_examples=100, deadline=None)
def test_mic_inside_touching_and_maximal(pts):
    assume(_spread_ok(pts))
    h = convex_hull(pts)
    c = max_inscribed_circle(h)
    A, b = hull_halfplanes(h)
    dist = b - A @ c.center  # distance of the centre to every edge line
    assert dist.min() >= -1e-9  # centre inside
    assert c.radius <= dist.min() + 1e-9  # disc inside every half-plane
    # touches: at least two edges at distance r (optimality of the Chebyshev centre)
    assert np.sum(np.abs(dist - c.radius) <= 1e-7 * max(1.0, c.radius)) >= 2
    # no smaller than a brute-force search over a grid of centres
    xs = np.linspace(h[:, 0].min(), h[:, 0].max(), 60)
    ys = np.linspace(h[:, 1].min(), h[:, 1].max(), 60)
    G = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    brute = np.max(np.min(b[None, :] - G @ A.T, axis=1))
    assert c.radius >= brute - 1e-9


@given(layouts, st.floats(0.05, 0.5))
@settings(max_examples=60, deadline=None)
def test_masks_agree_with_direct_point_in_circle(pts, spacing):
    assume(_spread_ok(pts))
    reg = partition(pts, 5.0, 5.0)
    _, _, xy = grid_points(5.0, 5.0, spacing)
    masks = reg.masks(xy)
    direct_i = np.array([math.hypot(x - reg.mec.center[0], y - reg.mec.center[1]) <= reg.mec.radius and
                         0 <= x <= 5 and 0 <= y <= 5 for x, y in xy])
    direct_w = np.array([math.hypot(x - reg.mic.center[0], y - reg.mic.center[1]) <= reg.mic.radius for x, y in xy])
    # allow disagreement only for points within 1e-12 m of a circle (floating-point ties)
    di = np.abs(np.hypot(*(xy - reg.mec.center).T) - reg.mec.radius) > 1e-12
    dw = np.abs(np.hypot(*(xy - reg.mic.center).T) - reg.mic.radius) > 1e-12
    assert np.array_equal(masks["receiving"][di], direct_i[di])
    assert np.array_equal(masks["activity"][dw], direct_w[dw])
    assert masks["reference"].all()
    # W lies inside the hull, which lies inside the MEC
    assert points_in_polygon(xy[masks["activity"]], reg.hull).all()
    assert not np.any(masks["activity"] & ~masks["receiving"])


def test_degenerate_layouts_are_named():
    with pytest.raises(GeometryError, match="at least 3 LEDs"):
        partition([[1, 1], [2, 2]], 5, 5)
    with pytest.raises(GeometryError, match="collinear"):
        partition([[1, 1], [2, 2], [3, 3], [4, 4]], 5, 5)
    with pytest.raises(GeometryError, match="coincide"):
        partition([[1, 1], [1, 1], [3, 1], [2, 4]], 5, 5)
    # an InputError: one line naming the field
    try:
        partition([[1, 1], [2, 2], [3, 3]], 5, 5)
    except InputError as err:
        assert "\n" not in str(err) and str(err).startswith("leds.positions_m")


def test_circle_rect_area_exact_cases():
    c = Circle(np.array([2.5, 2.5]), 1.0)
    assert circle_rect_area(c, 0, 5, 0, 5) == pytest.approx(math.pi, rel=1e-12)  # inside
    assert circle_rect_area(Circle(np.array([0.0, 2.5]), 1.0), 0, 5, 0, 5) == pytest.approx(math.pi / 2, rel=1e-12)
    assert circle_rect_area(Circle(np.array([0.0, 0.0]), 1.0), 0, 5, 0, 5) == pytest.approx(math.pi / 4, rel=1e-12)
    # circular segment: chord at distance 0.5 from the centre of a unit circle:
    # area of the cap beyond it = acos(0.5) - 0.5 sqrt(0.75) = 0.6141848
    seg = circle_rect_area(Circle(np.array([0.5, 2.5]), 1.0), 0, 5, 0, 5)
    assert seg == pytest.approx(math.pi - (math.acos(0.5) - 0.5 * math.sqrt(0.75)), rel=1e-12)
    assert circle_rect_area(Circle(np.array([9.0, 9.0]), 1.0), 0, 5, 0, 5) == 0.0


@given(st.floats(0.2, 4.8), st.floats(0.2, 4.8), st.floats(0.1, 4.0))
@settings(max_examples=40, deadline=None)
def test_circle_rect_area_vs_grid_count(cx, cy, r):
    c = Circle(np.array([cx, cy]), r)
    _, _, xy = grid_points(5.0, 5.0, 0.01)
    est = c.contains(xy).sum() * 1e-4
    # a 0.01 m grid counts the area to within the boundary cells: perimeter * cell size
    assert abs(circle_rect_area(c, 0, 5, 0, 5) - est) <= 2 * math.pi * r * 0.01 + 1e-9


def test_grid_points_cell_centres():
    xs, ys, xy = grid_points(5.0, 4.0, 0.5)
    assert len(xs) == 10 and len(ys) == 8
    assert xs[0] == pytest.approx(0.25) and xs[-1] == pytest.approx(4.75)
    assert xy.shape == (80, 2)
    assert np.allclose(xy.reshape(8, 10, 2)[0, :, 0], xs)  # row-major: rows are y
    # a side that is not a multiple of the spacing: cells still tile it exactly
    xs, _, _ = grid_points(5.0, 5.0, 0.3)
    assert len(xs) == 17 and xs[0] == pytest.approx(5 / 34)


def test_mic_of_a_rectangle_is_canonical():
    # a 3 x 1 rectangle: r = 0.5 and every centre on the mid-line segment x in [1.5, 3.5] is
    # optimal; the canonical choice is the midpoint (2.5, 2.5)
    rect = np.array([[1.0, 2.0], [4.0, 2.0], [4.0, 3.0], [1.0, 3.0]])
    c = max_inscribed_circle(convex_hull(rect))
    assert c.radius == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(c.center, [2.5, 2.5], atol=1e-9)


def test_square_layout_by_hand():
    # unit square of LEDs centred at (2.5, 2.5): MEC radius = half diagonal, MIC radius = half side
    pts = np.array([[2, 2], [3, 2], [3, 3], [2, 3], [2.5, 2.5]])
    reg = partition(pts, 5, 5)
    assert len(reg.hull) == 4
    assert reg.mec.radius == pytest.approx(math.sqrt(2) / 2, rel=1e-12)
    np.testing.assert_allclose(reg.mec.center, [2.5, 2.5], atol=1e-12)
    assert reg.mic.radius == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(reg.mic.center, [2.5, 2.5], atol=1e-9)
    assert reg.area_m2["activity"] == pytest.approx(math.pi / 4, rel=1e-9)
    assert reg.area_m2["receiving"] == pytest.approx(math.pi / 2, rel=1e-9)
