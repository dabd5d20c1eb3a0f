"""Geometry functions, without MuJoCo."""

import math

import numpy as np
import pytest

from robosuite_peg.models import shapes

SHAPES = shapes.SHAPES


def box_corners_xy(box: shapes.WallBox) -> np.ndarray:
    """(4, 2) corners of a wall box's footprint in the block frame, m."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    hx, hy = box.half_size[0], box.half_size[1]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array(box.center[:2])


def box_contains_xy(box: shapes.WallBox, xy: np.ndarray, tol: float = 0.0) -> bool:
    """Whether the point ``xy`` lies inside the footprint of ``box`` (strictly, by more than ``tol``)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    d = np.asarray(xy, dtype=float) - np.array(box.center[:2])
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    return bool(abs(local[0]) < box.half_size[0] - tol and abs(local[1]) < box.half_size[1] - tol)


@pytest.mark.parametrize("shape", SHAPES)
def test_clearance_is_exact(shape):
    size, clearance = 0.030, 0.002
    gap = shapes.hole_apothem(shape, size, clearance) - shapes.peg_apothem(shape, size)
    assert gap == pytest.approx(clearance / 2, abs=1e-12)


@pytest.mark.parametrize("shape", SHAPES)
def test_peg_fits_circumscribed_envelope(shape):
    verts = shapes.peg_cross_section(shape, 0.030)
    assert np.max(np.linalg.norm(verts, axis=1)) == pytest.approx(0.015, abs=1e-9)


def test_square_across_flats():
    assert shapes.peg_width("square", 0.030) == pytest.approx(0.030 / math.sqrt(2))
    assert shapes.hole_apothem("square", 0.030, 0.002) * 2 == pytest.approx(0.030 / math.sqrt(2) + 0.002)


@pytest.mark.parametrize("shape", SHAPES)
def test_walls_leave_hole_open_and_block_closed(shape):
    size, clearance, depth, half = 0.030, 0.002, 0.05, 0.12
    boxes = shapes.hole_wall_boxes(shape, size, clearance, depth, half)
    rng = np.random.default_rng(0)
    # No wall box reaches into the hole: sample points inside the hole cross-section.
    apo = shapes.hole_apothem(shape, size, clearance)
    pts = rng.uniform(-apo * 1.2, apo * 1.2, size=(4000, 2))
    inside = [p for p in pts if shapes.point_in_hole(shape, size, clearance, p)]
    assert len(inside) > 500
    for p in inside:
        assert not any(box_contains_xy(b, p, tol=1e-9) for b in boxes)
    # Every point of the block outside the hole is covered by some box (no gaps in the walls).
    outside = rng.uniform(-half * 0.999, half * 0.999, size=(4000, 2))
    for p in outside:
        if not shapes.point_in_hole(shape, size, clearance, p * 1.0) and np.linalg.norm(p) > apo / math.cos(math.pi / shapes.polygon_sides(shape)) + 1e-4:
            assert any(box_contains_xy(b, p) for b in boxes), p
    # Nothing sticks out of the block's footprint, and the top is flat at z = 0.
    for b in boxes:
        assert np.all(np.abs(box_corners_xy(b)) <= half + 1e-9)
        assert b.center[2] + b.half_size[2] == pytest.approx(0.0)
        assert b.center[2] - b.half_size[2] == pytest.approx(-depth)


def test_circle_hole_polygon_error_is_small():
    r = shapes.hole_apothem("circle", 0.030, 0.002)
    extra = r / math.cos(math.pi / shapes.CIRCLE_SEGMENTS) - r
    assert extra < 1e-4


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"shape": "star"}, "unknown peg shape"),
        ({"clearance": 0.0}, "clearance"),
        ({"clearance": -0.001}, "clearance"),
        ({"clearance": 0.05}, "clearance"),
        ({"hole_depth": -0.05}, "hole_depth"),
        ({"peg_length": float("nan")}, "peg_length"),
        ({"peg_size": 0.5}, "peg_size"),
    ],
)
def test_bad_dimensions_raise(kwargs, match):
    args = {"shape": "square", "peg_size": 0.03, "clearance": 0.002, "peg_length": 0.046, "hole_depth": 0.05}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        shapes.validate_dimensions(**args)


# ------------------------------------------------------------------------------------------ registry


def test_every_shape_has_one_name():
    assert shapes.get_shape("ngon:6") is shapes.get_shape("hexagon")
    assert shapes.get_shape("ngon:11") == shapes.Shape("ngon:11", 11)
    assert shapes.registered_shapes()[:1] == ("circle",) and set(shapes.SHAPES) <= set(shapes.registered_shapes())
    with pytest.raises(ValueError, match=r"ngon:3x.*valid shapes are .*'ngon:N' with 3 <= N <= 12"):
        shapes.get_shape("ngon:3x")
    with pytest.raises(ValueError, match="sides=2 must be an int >= 3"):
        shapes.Shape("digon", 2)


def test_a_shape_registered_from_outside_builds_and_inserts(request):
    """docs/extending.md's example: one register_shape call, then the task, the collector's shape list and
    the scripted inserter take the new name."""
    import robosuite

    from robosuite_peg.policies import ScriptedInserter

    decagon = shapes.register_shape(shapes.Shape("decagon", 10))
    request.addfinalizer(lambda: shapes.unregister_shape("decagon"))
    assert shapes.validate_shape("ngon:10") == "decagon"
    with pytest.raises(ValueError, match="already registered"):
        shapes.register_shape(shapes.Shape("decagon", 9))
    assert decagon.symmetry_angle == pytest.approx(math.pi / 5)
    env = robosuite.make("PegInHoleMultiShape", robots="UR5e", peg_shape="decagon", condition="paper",
                         use_camera_obs=False, has_offscreen_renderer=False, sensor_noise=None, seed=4)
    try:
        policy = ScriptedInserter()
        obs = env.reset()
        assert env.peg_shape == "decagon"
        names = [env.sim.model.geom_id2name(i) for i in range(env.sim.model.ngeom)]
        assert "peg_decagon" in names and sum(n is not None and n.startswith("hole_") for n in names) > 10
        for _ in range(200):
            obs, _, done, info = env.step(policy(env, obs["ft"]))
            if info["is_success"] or done:
                break
        assert info["outcome"] == "success"
    finally:
        env.close()
