"""No solver-artefact contact spikes (issue 32): every shape presses, drags and inserts with forces of one order.

The motion is ``benchmarks/contact_fit.py``'s :func:`press_drag_insert`: pressed on the block top 20 mm beside
the hole, dragged across the top at full speed while pressing, lifted over the hole and inserted; aligned and
0.8 mm off the axis, square-edged and with a 1 mm chamfer. With MuJoCo's native CCD the circle's cylinder got
single 2 ms substeps of 1 600-6 000 N in these motions (a bogus 51 mm deep contact against the block's large
outer slab boxes), 50-70x its 10 Hz reading; the model now uses libccd (``robosuite_peg.models.physics.NATIVECCD``).

Bounds per episode: the single-substep peak <= 3x the episode's 10 Hz peak or the 50 N tool-force limit, whichever
is larger (an impact lasts a few substeps, so a clean contact's substep peak is up to ~8x its 10 Hz step mean on
a fast drag, at 30-35 N, for every shape alike); <= 100 N; and the largest over the motions within 1.5x of the
square's.
"""

import numpy as np
import pytest
from conftest import benchmark_module

from robosuite_peg.models import physics

fit = benchmark_module("contact_fit")

SHAPES = ("circle", "triangle", "square", "hexagon", "pentagon", "octagon", "ngon:7")
CASES = [(0.0, 0.7), (0.0008, 2.0)]  # (offset from the axis m, direction of the start rad)
FORCE_LIMIT_N = 50.0


def _episodes(shape: str, chamfer: float) -> list:
    env = fit.make_fit_env(0.002, chamfer, peg_shape=shape)
    try:
        return [fit.press_drag_insert(env, offset, angle_rad=angle) for offset, angle in CASES]
    finally:
        env.close()


@pytest.fixture(scope="module")
def square():
    return {chamfer: _episodes("square", chamfer) for chamfer in (0.0, 0.001)}


@pytest.mark.parametrize("chamfer", [0.0, 0.001], ids=["square-edged", "chamfer-1mm"])
@pytest.mark.parametrize("shape", SHAPES)
def test_press_drag_insert_has_no_substep_spike(shape, chamfer, square):
    episodes = _episodes(shape, chamfer)
    for (offset, angle), r in zip(CASES, episodes, strict=True):
        case = f"{shape}, chamfer {chamfer * 1e3:g} mm, offset {offset * 1e3:g} mm, angle {angle}"
        assert r.peak_force_n <= max(3.0 * r.peak_force_10hz_n, FORCE_LIMIT_N), f"{case}: {r}"
        assert r.peak_force_n <= 100.0, f"{case}: {r}"
    worst, square_worst = max(r.peak_force_n for r in episodes), max(r.peak_force_n for r in square[chamfer])
    assert worst <= 1.5 * square_worst, f"{shape}: peak {worst:.1f} N over the motions vs the square's {square_worst:.1f} N"
    # The chamfered, aligned insertions go in (the motion does what it says).
    if chamfer > 0:
        assert all(r.depth_mm > 15.0 for (offset, _), r in zip(CASES, episodes, strict=True) if offset == 0.0)


def test_native_ccd_is_what_made_the_circle_spike(monkeypatch):
    """The check above can fail: with native CCD back on, the circle's drag has the artefact again."""
    monkeypatch.setattr(physics, "NATIVECCD", True)
    env = fit.make_fit_env(0.002, 0.0, peg_shape="circle")
    try:
        assert "nativeccd" not in env.sim.model.get_xml() or 'nativeccd="enable"' in env.sim.model.get_xml()
        peaks = [fit.press_drag_insert(env, 0.0, angle_rad=a) for a in (0.7, 2.0, 3.3, 4.6)]
    finally:
        env.close()
    assert max(r.peak_force_n for r in peaks) > 500.0
    assert max(r.peak_force_n / r.peak_force_10hz_n for r in peaks) > 10.0
    assert np.isfinite([r.peak_force_n for r in peaks]).all()
