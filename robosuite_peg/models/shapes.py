"""Pure geometry of the pegs and holes (no MuJoCo).

Every peg is a prism whose cross-section is inscribed in a circle of diameter ``peg_size`` (the same
envelope for all shapes). The hole's cross-section is the peg's cross-section offset outward by
``clearance / 2`` on every side, so ``clearance`` is the total (diametral) play:

* circle: hole diameter = peg diameter + clearance;
* regular polygons: hole apothem = peg apothem + clearance / 2 (across-flats + clearance for the
  square and the hexagon).

The hole's walls are built from boxes only (no convex decomposition of a concave body): one box per
side of the hole polygon, its inner face exactly on that side, extended along the side far enough to
close the corner with its neighbours, and thick enough to cover a square of half-width
``ring_half_width`` around the axis. Four slabs complete the block out to its outer half-width. The
circular hole is a regular ``CIRCLE_SEGMENTS``-gon whose *inscribed* circle has the hole's diameter,
so the radial play is exact at every face and at most ``(1/cos(pi/N) - 1) * R`` larger at the
vertices (0.08 mm for the default 32 segments and a 16 mm hole radius).

All lengths are metres. The hole axis is the z axis of the block frame, the entry at z = 0, and the
polygon of every shape has a vertex-free side facing +x (a flat side whose normal is +x) so that the
peg and hole are aligned when their frames are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robosuite_peg.registry import Registry

SHAPES: tuple[str, ...] = ("circle", "triangle", "square", "hexagon")
"""The peg cross-sections the task supports, in a fixed order (the order of the shape one-hot)."""

SIDES: dict[str, int] = {"triangle": 3, "square": 4, "pentagon": 5, "hexagon": 6, "octagon": 8}
"""Number of sides of each named polygonal cross-section."""

NGON_SIDES = (3, 12)
"""Range of side counts accepted as ``"ngon:N"`` (any regular polygon for shape-transfer tests)."""

MAX_CHAMFER_M = 0.005
"""Largest supported entry chamfer, m."""

CIRCLE_SEGMENTS = 32
"""Number of wall boxes that approximate the circular hole (its inscribed circle is exact)."""

PEG_SIZE_M = 0.030
"""Default diameter of the circle that circumscribes every peg's cross-section, m."""

CLEARANCE_M = 0.002
"""Default total clearance between peg and hole (diametral / across-flats), m (the paper's ~2 mm)."""

PEG_LENGTH_M = 0.046
"""Default peg length, m (paper Section 3.1)."""

HOLE_DEPTH_M = 0.050
"""Default hole depth, m (paper Section 3.1)."""


@dataclass(frozen=True)
class Shape:
    """A peg cross-section and its hole: a regular polygon of ``sides`` sides, or the circle (``sides=None``).

    Everything the task needs of a shape: its cross-section and apothem (the peg), its symmetry (the
    scripted inserter's yaw), the hole's polygon (the wall boxes, :func:`hole_wall_boxes`) and the
    containment test (the outcome classes), and the peg's MJCF geom (:meth:`peg_geom`). A new shape is one
    :func:`register_shape` call (see ``docs/extending.md``); a subclass can override any of these.
    """

    name: str
    sides: int | None = None

    def __post_init__(self) -> None:
        if self.sides is not None and not (isinstance(self.sides, int) and self.sides >= 3):
            raise ValueError(f"Shape {self.name!r}: sides={self.sides!r} must be an int >= 3 (or None: the circle)")

    def apothem(self, peg_size: float) -> float:
        """Distance from the peg axis to the middle of a side (circle: its radius), m."""
        radius = peg_size / 2.0
        return radius if self.sides is None else radius * math.cos(math.pi / self.sides)

    def width(self, peg_size: float) -> float:
        """Smallest width of the peg cross-section (the narrowest slot it fits through), m.

        Circle: its diameter; even polygons: across-flats; odd polygons: apothem + circumradius (a side
        to the opposite vertex).
        """
        if self.sides is not None and self.sides % 2 == 1:
            return self.apothem(peg_size) + peg_size / 2.0
        return 2.0 * self.apothem(peg_size)

    @property
    def symmetry_angle(self) -> float:
        """Smallest rotation about the axis that maps the shape onto itself, rad (circle: 0, any yaw fits)."""
        return 0.0 if self.sides is None else 2.0 * math.pi / self.sides

    @property
    def hole_sides(self) -> int:
        """Sides of the hole's polygon (the circle's hole: a :data:`CIRCLE_SEGMENTS`-gon around it)."""
        return CIRCLE_SEGMENTS if self.sides is None else self.sides

    def cross_section(self, peg_size: float) -> np.ndarray:
        """(n, 2) vertices of the peg's cross-section (circle: a 64-gon, for plotting only), m."""
        if self.sides is None:
            angles = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
            return np.stack([np.cos(angles), np.sin(angles)], axis=1) * peg_size / 2.0
        return polygon_vertices(self.sides, self.apothem(peg_size))

    def hole_apothem(self, peg_size: float, clearance: float) -> float:
        """Distance from the hole axis to each wall face, m (peg apothem + clearance / 2)."""
        return self.apothem(peg_size) + clearance / 2.0

    def contains(self, peg_size: float, clearance: float, xy: np.ndarray) -> bool:
        """Whether the point ``xy`` (block frame, m) lies inside the hole's cross-section."""
        angles = side_normal_angles(self.hole_sides)
        normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return bool(np.all(normals @ np.asarray(xy, dtype=float) <= self.hole_apothem(peg_size, clearance)))

    def peg_geom(self, peg_size: float, peg_length: float) -> dict:
        """The peg's MJCF geom, base at z = 0 and tip at z = ``peg_length`` of the peg body.

        Returns ``{"type": "cylinder" | "box", "size": (...), "pos": (...)}`` for the primitives (the circle, the
        square), ``{"type": "mesh", "vertices": (2n, 3) array}`` for a prism mesh (the other polygons).
        """
        centre = (0, 0, peg_length / 2.0)
        if self.sides is None:
            return {"type": "cylinder", "size": (peg_size / 2.0, peg_length / 2.0), "pos": centre}
        if self.sides == 4:
            half = self.apothem(peg_size)
            return {"type": "box", "size": (half, half, peg_length / 2.0), "pos": centre}
        xy = self.cross_section(peg_size)
        bottom = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
        top = np.concatenate([xy, np.full((len(xy), 1), peg_length)], axis=1)
        return {"type": "mesh", "vertices": np.concatenate([bottom, top], axis=0)}


_REGISTRY: Registry = Registry("peg shape", "shapes", item_type=Shape)
_FAMILIES: dict[str, tuple] = {}


def register_shape(shape: Shape, overwrite: bool = False) -> Shape:
    """Make ``shape`` a valid ``peg_shape`` everywhere (the task, the collector, evaluation scenarios); returns it.

    ``overwrite`` replaces a shape of the same name (else ``ValueError``). Worker processes (the local
    engine's, Ray's) see it when the module that registers it is imported there too (e.g. a plugin imported
    at the top of the script that builds the env).
    """
    name = getattr(shape, "name", None)
    if isinstance(name, str) and (":" in name or not name):
        raise ValueError(f"shape name {name!r} must be non-empty without ':' (reserved for families like 'ngon:N')")
    return _REGISTRY.register(name, shape, overwrite)


def unregister_shape(name: str) -> None:
    """Remove a registered shape (tests that register one clean up with this)."""
    _REGISTRY.unregister(name)


def register_shape_family(prefix: str, factory, valid: str) -> None:
    """Names ``"<prefix>:<arg>"`` made by ``factory(arg) -> Shape`` (``ValueError`` for a bad ``arg``); ``valid``
    describes the accepted names in error messages (e.g. ``"'ngon:N' with 3 <= N <= 12"``)."""
    _FAMILIES[prefix] = (factory, valid)


def registered_shapes() -> tuple[str, ...]:
    """The registered shape names, in registration order (the circle, the named polygons of :data:`SIDES`, then yours)."""
    return tuple(_REGISTRY)


def _valid_text() -> str:
    return ", ".join([repr(list(_REGISTRY)), *(v for _, v in _FAMILIES.values())])


def get_shape(shape: str | Shape) -> Shape:
    """The :class:`Shape` of a name (``"circle"``, ``"ngon:7"``, a registered name), or ``ValueError`` naming the valid ones.

    A family name that matches a registered shape gets that shape (``"ngon:4"`` is ``"square"``), so one
    shape has one name everywhere.
    """
    if isinstance(shape, Shape):
        return shape
    if isinstance(shape, str) and shape in _REGISTRY:
        return _REGISTRY[shape]
    if isinstance(shape, str) and ":" in shape and shape.split(":", 1)[0] in _FAMILIES:
        prefix, arg = shape.split(":", 1)
        try:
            made = _FAMILIES[prefix][0](arg)
        except ValueError as e:
            raise ValueError(f"peg shape {shape!r}: {e}; valid shapes are {_valid_text()}") from None
        same = [s for s in _REGISTRY.values() if s.sides == made.sides and type(s) is type(made)]
        return same[0] if same else made
    raise ValueError(f"unknown peg shape {shape!r}; valid shapes are {_valid_text()}")


def validate_shape(shape: str) -> str:
    """The canonical name of ``shape`` (:func:`get_shape`), or ``ValueError`` naming the valid shapes.

    Accepted: the four paper shapes (:data:`SHAPES`), ``"pentagon"``, ``"octagon"``, any shape registered with
    :func:`register_shape`, and ``"ngon:N"`` for any regular N-gon with N in :data:`NGON_SIDES`.
    """
    return get_shape(shape).name


def _ngon(arg: str) -> Shape:
    try:
        n = int(arg)
    except ValueError:
        raise ValueError(f"{arg!r} is not a number of sides") from None
    if not NGON_SIDES[0] <= n <= NGON_SIDES[1]:
        raise ValueError(f"{n} sides is outside [{NGON_SIDES[0]}, {NGON_SIDES[1]}]")
    return Shape(f"ngon:{n}", n)


register_shape(Shape("circle"))
for _name, _n in SIDES.items():
    register_shape(Shape(_name, _n))
register_shape_family("ngon", _ngon, f"'ngon:N' with {NGON_SIDES[0]} <= N <= {NGON_SIDES[1]}")


def n_sides(shape: str) -> int | None:
    """Number of sides of a polygonal shape (``None`` for the circle)."""
    return get_shape(shape).sides


def symmetry_angle(shape: str) -> float:
    """Smallest rotation about the axis that maps the shape onto itself, rad (circle: 0, any yaw fits)."""
    return get_shape(shape).symmetry_angle


def peg_apothem(shape: str, peg_size: float) -> float:
    """Distance from the peg axis to the middle of a side (circle: its radius), m."""
    return get_shape(shape).apothem(peg_size)


def peg_width(shape: str, peg_size: float) -> float:
    """Smallest width of the peg cross-section (:meth:`Shape.width`), m."""
    return get_shape(shape).width(peg_size)


def validate_dimensions(
    shape: str,
    peg_size: float,
    clearance: float,
    peg_length: float,
    hole_depth: float,
    chamfer: float = 0.0,
) -> None:
    """Raise ``ValueError`` naming the bad value and its valid range if the peg/hole cannot be built."""
    validate_shape(shape)
    if not np.isfinite(chamfer) or not 0.0 <= chamfer <= MAX_CHAMFER_M:
        raise ValueError(f"chamfer_m={chamfer!r} must lie in [0, {MAX_CHAMFER_M}] m")
    for name, value in (("peg_size", peg_size), ("peg_length", peg_length), ("hole_depth", hole_depth)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name}={value!r} must be a finite positive length in metres (> 0)")
    if not 0.005 <= peg_size <= 0.08:
        raise ValueError(f"peg_size={peg_size!r} m is outside the supported range [0.005, 0.08] m")
    width = peg_width(shape, peg_size)
    if not np.isfinite(clearance) or not 0.0 < clearance < width:
        raise ValueError(
            f"clearance={clearance!r} m must lie in the open interval (0, {width:.4f}) m "
            f"(0 < clearance < the {shape} peg's width)"
        )
    if not 0.01 <= peg_length <= 0.2:
        raise ValueError(f"peg_length={peg_length!r} m is outside the supported range [0.01, 0.2] m")
    if not 0.01 <= hole_depth <= 0.2:
        raise ValueError(f"hole_depth={hole_depth!r} m is outside the supported range [0.01, 0.2] m")


def polygon_sides(shape: str) -> int:
    """Number of sides of the polygon used for the hole of ``shape`` (circle: ``CIRCLE_SEGMENTS``)."""
    return get_shape(shape).hole_sides


def side_normal_angles(n_sides: int) -> np.ndarray:
    """Angles (rad) of the outward normals of a regular polygon's sides; the first normal is +x."""
    return 2.0 * math.pi * np.arange(n_sides) / n_sides


def polygon_vertices(n_sides: int, apothem: float) -> np.ndarray:
    """(n, 2) vertices of a regular polygon with the given apothem, sides normal to ``side_normal_angles``."""
    circumradius = apothem / math.cos(math.pi / n_sides)
    angles = side_normal_angles(n_sides) + math.pi / n_sides
    return np.stack([circumradius * np.cos(angles), circumradius * np.sin(angles)], axis=1)


def peg_cross_section(shape: str, peg_size: float) -> np.ndarray:
    """(n, 2) vertices of a polygonal peg's cross-section (circle: a 64-gon for plotting only), m."""
    return get_shape(shape).cross_section(peg_size)


def hole_apothem(shape: str, peg_size: float, clearance: float) -> float:
    """Distance from the hole axis to each wall face, m (peg apothem + clearance / 2)."""
    return get_shape(shape).hole_apothem(peg_size, clearance)


def point_in_hole(shape: str, peg_size: float, clearance: float, xy: np.ndarray) -> bool:
    """Whether the point ``xy`` (block frame, m) lies inside the hole's cross-section."""
    return get_shape(shape).contains(peg_size, clearance, xy)


@dataclass(frozen=True)
class WallBox:
    """One box of the hole block, in the block frame (entry plane at z = 0, block below it).

    Attributes:
        center: (x, y, z) centre, m.
        half_size: (hx, hy, hz) half extents along the box's own axes, m.
        yaw: rotation of the box about z, rad (its local +x is the outward normal for side walls).
        pitch: then a rotation about the box's own y axis, rad (chamfer boxes: -45 deg, so their
            inner face leans outward towards the entry).
    """

    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    yaw: float
    pitch: float = 0.0

    @property
    def quat(self) -> tuple[float, float, float, float]:
        """Orientation (w, x, y, z): ``Rz(yaw) Ry(pitch)``."""
        cy, sy = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        cp, sp = math.cos(self.pitch / 2), math.sin(self.pitch / 2)
        return (cy * cp, -sy * sp, cy * sp, sy * cp)


def hole_wall_boxes(
    shape: str,
    peg_size: float,
    clearance: float,
    hole_depth: float,
    block_half_width: float,
    ring_half_width: float | None = None,
    chamfer: float = 0.0,
) -> list[WallBox]:
    """Boxes that make a block of half-width ``block_half_width`` with the hole of ``shape`` through it.

    The block spans z in [-hole_depth, 0]. The side walls are one box per polygon side; four slabs
    fill the rest of the block outside the square ``|x|, |y| <= ring_half_width``.

    With a 45-degree entry ``chamfer`` (m) each side gets three boxes: the wall below ``z = -chamfer``,
    a top box whose inner face is the side moved out by ``chamfer`` (``z`` in [-chamfer, 0]), and a box
    pitched by 45 degrees whose inner face joins the two edges. Every box lies in its own side's
    half-space outside the hole at its height, so no box can intrude into the hole (or its chamfer),
    whatever its extent along the side.

    Raises:
        ValueError: if the block is too small to hold the hole.
    """
    n_sides = polygon_sides(shape)
    apothem = hole_apothem(shape, peg_size, clearance)
    circumradius = (apothem + chamfer) / math.cos(math.pi / n_sides)
    if ring_half_width is None:
        ring_half_width = circumradius + 0.01
    if ring_half_width <= circumradius:
        raise ValueError(f"ring_half_width={ring_half_width} m must exceed the hole circumradius {circumradius:.4f} m")
    if block_half_width <= ring_half_width:
        raise ValueError(f"block_half_width={block_half_width} m must exceed ring_half_width={ring_half_width} m")
    # The ring of side boxes must cover the square |x|,|y| <= ring_half_width: its inner boundary is the
    # polygon (apothem a), its outer boundary the polygon offset by the thickness t, whose inscribed circle
    # (radius a + t) must contain the square's corners.
    thickness = ring_half_width * math.sqrt(2.0) - apothem + 0.002
    side_length = 2.0 * apothem * math.tan(math.pi / n_sides)
    # Extending each box past the vertices by t * tan(pi / n) (half the exterior angle) closes the corner.
    half_length = side_length / 2.0 + thickness * math.tan(math.pi / n_sides) + 0.001
    if chamfer > 0:
        # Long enough along the side for the wider top opening too.
        half_length += chamfer * math.tan(math.pi / n_sides)
    half_z = (hole_depth - chamfer) / 2.0
    boxes = []
    for angle in side_normal_angles(n_sides):
        c, s = math.cos(angle), math.sin(angle)
        r = apothem + thickness / 2.0
        boxes.append(WallBox((r * c, r * s, -chamfer - half_z), (thickness / 2.0, half_length, half_z), float(angle)))
        if chamfer > 0:
            top_t = thickness - chamfer
            r = apothem + chamfer + top_t / 2.0
            boxes.append(WallBox((r * c, r * s, -chamfer / 2.0), (top_t / 2.0, half_length, chamfer / 2.0), float(angle)))
            # The chamfer face runs from (apothem, -chamfer) to (apothem + chamfer, 0) in (radial, z);
            # the box (thickness = chamfer along the face normal) sits behind it, below the top.
            face_mid_r, face_mid_z = apothem + chamfer / 2.0, -chamfer / 2.0
            depth = chamfer / 2.0
            r = face_mid_r + depth / math.sqrt(2.0)
            z = face_mid_z - depth / math.sqrt(2.0)
            # Pitched by -45 deg: local x runs up the face, local z is the face's normal into the hole.
            boxes.append(WallBox((r * c, r * s, z), (chamfer / math.sqrt(2.0), half_length, depth),
                                 float(angle), pitch=-math.pi / 4))
    # Outer slabs: +x and -x span the full width, +y and -y fill between them (always the full depth).
    half_z = hole_depth / 2.0
    outer = (block_half_width - ring_half_width) / 2.0
    mid = ring_half_width + outer
    for sign in (1.0, -1.0):
        boxes.append(WallBox((sign * mid, 0.0, -half_z), (outer, block_half_width, half_z), 0.0))
        boxes.append(WallBox((0.0, sign * mid, -half_z), (ring_half_width, outer, half_z), 0.0))
    return boxes
