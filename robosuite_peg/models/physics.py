"""Physics settings of the task's model: the contact model and the arm's joint properties.

Two seams, both applied by :meth:`PegInHoleMultiShape._load_model` to the assembled MJCF:

* :func:`configure_contacts`: the solver and contact parameters that keep tight fits (down to 0.1 mm
  clearance) and chamfers simulating right (see the constants for the measured reasons);
* :func:`configure_arm`: the arm's joint properties that set the inertia the tool reflects into a contact.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

MULTICCD = True
"""MuJoCo's ``multiccd`` flag: convex-convex pairs (the mesh pegs, the cylinder against the wall boxes)
get several contact points per pair instead of one, so a peg face resting on a wall does not rock."""

NATIVECCD = False
"""MuJoCo's ``nativeccd`` flag (its own GJK/EPA, the default since MuJoCo 3.2); ``False``: libccd's, MuJoCo's
collider before that. Read when the model is built (a benchmark sets it before making the env).

Why off (issue 32, ``benchmarks/contact_spikes.py``): with native CCD, a convex peg (the circle's cylinder most
often, the hexagon's mesh rarely) resting on or sliding across the block top against the large outer slab boxes
(100+ mm) now and then gets a contact 51 mm deep with a sideways normal, a single 2 ms substep of 500-6 000 N; the
10 Hz reading of the same step is ~15-120 N. It is the known native-CCD trouble with boxes much larger than the
other geom (google-deepmind/mujoco_warp#1430: the C collider with ``nativeccd`` off stays correct). With libccd
the circle's worst per-episode single-substep peak is 0.97-1.04x the square's on the same motions (1.14x in a
trained policy's rollouts), no episode of any shape goes above 100 N, and a step costs the same (0.93-1.00x).
Box-box (the square peg, the default training shape) never used CCD: its contacts are unchanged."""


CONTACT_SOLREF = (0.02, 1.0)
"""``solref`` (time constant s, damping ratio) of the peg and hole-block geoms: MuJoCo's default. A
stiffer time constant sinks less but raises impact spikes in proportion (measured, 0.2 mm fit, aligned
insertion at 20 mm/s: 0.02 s -> 33 N single-substep peak, 0.01 s -> 68 N, 0.005 s -> 140 N)."""
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
"""``solimp`` of the peg and hole-block geoms: impedance 0.95 -> 0.99 over 1 mm of penetration (MuJoCo's
default is 0.9 -> 0.95). Measured: a 24 N press of the square peg on the block top sinks 0.061 mm
(0.124 mm with the default), i.e. ~0.05 mm at 20 N, well inside a 0.1 mm fit, with the same impact
peaks as the default."""
TASK_GEOM_PREFIXES = ("peg_", "hole_")
"""Geoms the contact parameters apply to: the pegs (and the sensor housing) and the hole blocks' walls."""


def _option(root: ET.Element) -> ET.Element:
    option = root.find("option")
    if option is None:
        option = ET.SubElement(root, "option")
    return option


def configure_contacts(root: ET.Element) -> None:
    """Set the solver options and contact flags of the whole model (in place)."""
    option = _option(root)
    flag = option.find("flag")
    if flag is None:
        flag = ET.SubElement(option, "flag")
    if MULTICCD:
        flag.set("multiccd", "enable")
    flag.set("nativeccd", "enable" if NATIVECCD else "disable")
    for geom in root.iter("geom"):
        if geom.get("name", "").startswith(TASK_GEOM_PREFIXES):
            geom.set("solref", " ".join(f"{v:g}" for v in CONTACT_SOLREF))
            geom.set("solimp", " ".join(f"{v:g}" for v in CONTACT_SOLIMP))


ARM_ARMATURE_KG_M2: float | None = 0.1
"""Joint armature of every arm joint, kg m^2 (``None``: leave robosuite's value).

Armature is the motor rotor's inertia reflected through the gearbox, ``I_rotor N^2``. robosuite gives
every robot the same generic ``5 / (i + 1)`` kg m^2 for joint ``i`` (5, 2.5, 1.7, 1.25, 1.0, 0.83:
``RobotModel.__init__``), which on the UR5e reflects 20 kg along z at the peg tip (operational-space
inertia at the push pose beside the hole; 5-31 kg over its principal axes) against ~8 kg with 0.1, most
of it the links' own mass. 0.1 kg m^2 is what MuJoCo Menagerie's UR5e model uses for all six joints
(``universal_robots_ur5e/ur5e.xml``, classes ``size3`` and ``size1``); it is the order of a harmonic
drive's ratio (UR: 101) squared times a ~1e-5 kg m^2 servo rotor. The wrist's 0.83-1.25 kg m^2 of
robosuite's default is ~300x the wrist links' own inertia. The reflected mass sets the impulse a rigid
contact has to absorb at a given approach speed (see ``benchmarks/force_realism.py``)."""


def configure_arm(robot_model) -> None:
    """Set the arm's joint armature (in place, before the model compiles) to :data:`ARM_ARMATURE_KG_M2`.

    Read at call time, so a benchmark can build the old model by setting the constant to ``None``
    before the env is made.
    """
    if ARM_ARMATURE_KG_M2 is None:
        return
    robot_model.set_joint_attribute("armature", np.full(robot_model.dof, float(ARM_ARMATURE_KG_M2)), force=True)
