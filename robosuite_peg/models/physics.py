"""Physics settings of the task's model: the contact model and the arm's joint properties.

Two seams, both applied by :meth:`PegInHoleMultiShape._load_model` to the assembled MJCF:

* :func:`configure_contacts`: the solver and contact parameters that keep tight fits (down to 0.1 mm
  clearance) and chamfers simulating right (see the constants for the measured reasons);
* :func:`configure_arm`: the arm's joint properties that set the inertia the tool reflects into a contact.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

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


def configure_arm(robot_model) -> None:
    """Adjust the arm's joints (in place) before the model compiles; nothing is changed yet."""
    del robot_model
