"""The admittance controller's per-tick math, as pure functions of arrays and numbers.

:class:`~robosuite_peg.controllers.admittance.AdmittanceController` owns the state (the reference, the
compliant offset, the low-passed force) and calls these in the order its ``run_controller`` documents.
Every function here does the same floating-point operations in the same order as the controller did
inline before the split, so trajectories are unchanged bit for bit.

The terms, per world axis (paper Section 2.3.3: "the position adjustment amount is corrected by using
the admittance control based on the contact force information fed back in real time from the
environment so that the robot movement has compliance during the contact process"):

* :func:`lowpass_gain`: first-order low-pass of the measured force;
* :func:`limit_hold`, :func:`contact_normal`, :func:`limit_shift`, :func:`without_push`: the soft
  force limit, which stops the reference pushing into the contact;
* :func:`speed_cap_excess`, :func:`cap_speed`: the reference's speed cap near and in contact;
* :func:`deadband`, :func:`admittance_step`: the admittance law ``M xc'' + D xc' + K xc = F_ext``;
* :func:`clip_norm`, :func:`orientation_error`: the inner loop's bounded position error and its
  orientation error.
"""

from __future__ import annotations

import math

import numpy as np

from robosuite_peg.sensors import _norm


def lowpass_gain(dt: float, cutoff_hz: float) -> float:
    """Gain ``alpha`` of the first-order low-pass ``y += alpha (x - y)`` at tick ``dt`` (s) and cut-off
    ``cutoff_hz`` (Hz): ``alpha = dt / (dt + RC)``, ``RC = 1 / (2 pi f_c)``.

    Why: contact onsets in a rigid simulation are 2 ms impulses of hundreds of N; fed straight into the
    admittance law they would kick the reference (and trip the force limit). The default cut-off, 10 Hz,
    is the policy's own rate (one adjustment step per 0.1 s, paper Section 3.2.2).
    """
    return dt / (dt + 1.0 / (2.0 * np.pi * cutoff_hz))


def limit_hold(magnitude: float, force_limit: float, band: float) -> tuple[bool, float]:
    """Soft force limit: ``(limited, hold)`` for a (low-passed) force ``magnitude`` (N).

    ``limited``: the force is inside the band ``(band * force_limit, force_limit]`` or over the limit.
    ``hold``: the share (0-1) of the reference's advance into the contact to cancel: 0 below the band,
    rising linearly across it, 1 at and over the limit.

    Why a band: a hard switch at the limit (``band`` 1) toggled every 2 ms tick: in a 25 N push held by
    the limit (``benchmarks/force_realism.py --ablation``) it left the end-of-step force up to 29 % off the
    step mean, the band 0.4 %; a switch with hysteresis (enter at the limit, leave at 0.8 of it), tried
    first, still cycled about once per policy step (14 %). With the linear band the force comes to rest at
    the limit instead of switching about it.
    """
    band_lo = force_limit * band
    limited = magnitude > band_lo
    if magnitude >= force_limit:
        hold = 1.0
    elif limited:
        hold = (magnitude - band_lo) / (force_limit - band_lo)
    else:
        hold = 0.0
    return limited, hold


def contact_normal(force: np.ndarray, tool_axis: np.ndarray | None) -> np.ndarray:
    """Unit contact normal (world, from the contact into the tool) estimated from ``force`` (world, N).

    ``tool_axis`` (the F/T sensor's z, world frame) given: the force is split into its share along the
    tool axis and across it; the larger share is the normal (a face contact pushes along the axis, a wall
    across it), the smaller one is taken for friction, which Coulomb bounds below the normal force for a
    friction coefficient below 1. Why: the limit's retreat along the measured force followed the
    friction sideways, and a push on the block top walked the tool off (``limit_retreat_direction``).
    ``tool_axis`` ``None``: the measured force's direction, friction included (the old behaviour).
    Zero force: a zero vector.
    """
    magnitude = _norm(force)
    if magnitude <= 0.0:
        return np.zeros(3)
    if tool_axis is None:
        return force / magnitude
    axial = float(force @ tool_axis)
    across = force - axial * tool_axis
    across_norm = _norm(across)
    if abs(axial) >= across_norm:
        return math.copysign(1.0, axial) * tool_axis
    return across / across_norm


def limit_shift(advance: np.ndarray, normal: np.ndarray, magnitude: float, force_limit: float, hold: float,
                retreat_speed: float, dt: float) -> np.ndarray:
    """This tick's shift of the reference (m, world) under the soft force limit: the share ``hold`` of the
    tick's ``advance`` into the contact (against ``normal``) cancelled, plus a retreat along ``normal`` at
    ``retreat_speed`` (m/s) per 100 % of force over the limit, capped at 200 %.

    Why the retreat: cancelling the advance only holds the reference where it is, and a stiff ``K`` would
    hold ``K d`` above the limit; backing off faster the larger the excess makes it settle at the limit.
    At 200 % the retreat rate stops growing, so a momentary spike far over the limit (an impact) moves the
    reference back by at most ``2 * retreat_speed * dt`` a tick.
    """
    along = float(advance @ normal)
    excess = max(0.0, magnitude - force_limit) / force_limit
    return (hold * max(0.0, -along) + min(excess, 2.0) * retreat_speed * dt) * normal


def without_push(vec: np.ndarray, normal: np.ndarray, hold: float) -> np.ndarray:
    """``vec`` with the share ``hold`` of its component into the contact (against ``normal``) removed; the
    component away from the contact and across it are kept.

    Why: under the force limit neither a new set-point increment nor the trajectory's feed-forward
    velocity and acceleration may push into the contact, or the inner loop would push through the limit.
    """
    return vec - hold * min(0.0, float(vec @ normal)) * normal


def speed_cap_excess(x_prev: np.ndarray, x_d: np.ndarray, cap: float, dt: float) -> np.ndarray | None:
    """The part of this tick's reference advance ``x_d - x_prev`` beyond ``cap * dt`` (m; ``None`` when
    the advance is within it).

    Why: a rigid contact stops the arm's reflected inertia within a couple of 2 ms ticks, so the impact
    force grows with the approach speed (about 870 N per m/s with this model's contacts and arm: a
    full-action descent, 0.19 m/s at the min-jerk peak, peaked at 200-600 N); no controller running at the
    simulation rate can brake after the touch, so the reference has to be slow before it. The excess is
    dropped from the segment and the set-point, not queued behind the cap.
    """
    advance = x_d - x_prev
    length = _norm(advance)
    if length > cap * dt:
        return advance * (1.0 - cap * dt / length)
    return None


def cap_speed(v: np.ndarray, cap: float) -> np.ndarray:
    """``v`` scaled down to the speed ``cap`` (m/s) if it is faster: the feed-forward velocity of a capped
    reference must not ask for more than the reference does."""
    speed = _norm(v)
    if speed > cap:
        return v * (cap / speed)
    return v


def deadband(force: np.ndarray, magnitude: float, width: float) -> np.ndarray:
    """``force`` (N) shortened by ``width`` N along its direction (zero below it); ``magnitude`` is its norm.

    Why: in free space the compensated reading is not exactly zero (the compensation models the tool's
    gravity and inertia, not every residual); the dead-band keeps the admittance from yielding to those
    residuals. The 0.3 N default is well below the paper's ~1 N contact forces (Section 3.2.2, Fig. 8) and
    its 2 N success criterion (Section 3.1).
    """
    return force * max(0.0, 1.0 - width / magnitude) if magnitude > 0 else force


def admittance_step(f: np.ndarray, offset_pos: np.ndarray, offset_vel: np.ndarray, mass: np.ndarray,
                    damping: np.ndarray, stiffness: np.ndarray, dt: float) -> np.ndarray:
    """One semi-implicit Euler tick of the admittance law ``M xc'' + D xc' + K xc = f`` per world axis;
    updates ``offset_vel`` then ``offset_pos`` in place and returns ``xc''`` (the feed-forward acceleration
    of the compliant offset).

    Why each term (paper Section 2.3.3, the "admittance controller" that makes the motion compliant):

    * ``f``: the contact force drives the offset, so the tool yields to the environment instead of
      fighting it; in contact it settles where ``K xc`` balances ``f``: pressing ``d`` into a rigid
      surface gives ``F ~ K d`` (200 N/m x 10 mm = 2 N, the paper's ~1 N contact scale);
    * ``K xc``: the spring back to the reference, so the offset vanishes once the contact does;
    * ``D xc'``: overdamped (``zeta`` 4 by default): an underdamped offset bounced off a rigid surface
      and chattered on and off the contact;
    * ``M xc''``: the virtual mass sets how fast the offset responds (natural frequency ``sqrt(K / M)``,
      10 rad/s by default) and, with ``D``, how much a 2 ms force impulse moves it.
    """
    acc_c = (f - damping * offset_vel - stiffness * offset_pos) / mass
    offset_vel += acc_c * dt
    offset_pos += offset_vel * dt
    return acc_c


def clip_norm(err: np.ndarray, max_norm: float) -> np.ndarray:
    """``err`` scaled in place to at most ``max_norm`` long; returns it.

    Why: the inner loop pushes with about ``Lambda kp err``; bounding the tracking error bounds that
    force (about ``Lambda * kp * max_tracking_error``), so a jammed peg cannot wind the arm up.
    """
    norm = _norm(err)
    if norm > max_norm:
        err *= max_norm / norm
    return err


def orientation_error(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """robosuite's ``control_utils.orientation_error``, ``0.5 (c1 x d1 + c2 x d2 + c3 x d3)`` over the columns, in
    Python floats (the same operations in the same order as numpy's, so the same bits; a tenth of the cost of
    nine small-array operations, at the simulation rate)."""
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = current.tolist()
    (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = desired.tolist()
    # Column j of a matrix m is (m0j, m1j, m2j); x of the cross product of columns a, b is a1 b2 - a2 b1.
    ex = ((c10 * d20 - c20 * d10) + (c11 * d21 - c21 * d11)) + (c12 * d22 - c22 * d12)
    ey = ((c20 * d00 - c00 * d20) + (c21 * d01 - c01 * d21)) + (c22 * d02 - c02 * d22)
    ez = ((c00 * d10 - c10 * d00) + (c01 * d11 - c11 * d01)) + (c02 * d12 - c12 * d02)
    return np.array([0.5 * ex, 0.5 * ey, 0.5 * ez])
