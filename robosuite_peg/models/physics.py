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
