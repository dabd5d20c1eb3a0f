"""The tool on the flange: a 6-axis F/T sensor housing and the four pegs.

robosuite's null gripper (``gripper_types=None``) is a body between the flange and the tool with a
``force_ee`` / ``torque_ee`` sensor pair at its ``ft_frame`` site; it becomes the F/T sensor. Its
placeholder inertia (0.3 kg, 1e-2 kg m^2) is replaced by the housing's real one, and the peg body
hangs below it with all four shapes built in; inactive shapes are made non-colliding and invisible
at run time. The peg has an explicit ``<inertial>`` (robosuite compiles with
``inertiagrouprange="0 0"``, so geoms outside group 0 carry no mass).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from robosuite.utils.mjcf_utils import array_to_string

from robosuite_peg.models import shapes

FT_HOUSING_RADIUS_M = 0.0375
"""F/T sensor housing radius, m (a Robotiq FT-300-like 75 mm puck)."""
FT_HOUSING_LENGTH_M = 0.0375
"""F/T sensor housing length along the tool axis, m."""
FT_HOUSING_MASS_KG = 0.3
"""F/T sensor housing mass, kg."""
PEG_MASS_KG = 0.06
"""Peg mass, kg (about an aluminium peg of the default size)."""
PEG_RGBA = (0.95, 0.55, 0.1, 1.0)
"""Peg colour (bright, so the camera sees it against the block)."""
HIDDEN_GROUP = 5
"""Geom group of inactive pegs (not drawn by any default renderer)."""


def _cylinder_inertia(mass: float, radius: float, length: float) -> np.ndarray:
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    return np.array([ixx, ixx, 0.5 * mass * radius**2])


def build_tool(
    robot_model,
    gripper_prefix: str,
    peg_size: float,
    peg_length: float,
    friction: float = 0.6,
    shape_names: tuple[str, ...] = shapes.SHAPES,
) -> dict[str, str]:
    """Add the F/T housing and the four pegs to the null gripper of ``robot_model`` (in place).

    Args:
        robot_model: robosuite ``RobotModel`` that already holds its null gripper.
        gripper_prefix: the gripper's naming prefix, e.g. ``"gripper0_right_"``.
        peg_size, peg_length: peg geometry, m.
        friction: sliding friction of the pegs.
        shape_names: the pegs to build (canonical names, :func:`shapes.validate_shape`).

    Returns:
        Names of the elements created: ``{"peg_body", "tip_site", "nominal_tip_site", "housing_geom",
        <shape>: geom name}``. ``tip_site`` is on the peg (the true tip, which in-hand error moves);
        ``nominal_tip_site`` is on the sensor body where the tip is when the peg sits as designed
        (what the robot believes: ``peg_pose`` reads it).
    """
    root = robot_model.worldbody
    sensor_body = root.find(f".//body[@name='{gripper_prefix}null_gripper']")
    if sensor_body is None:
        raise ValueError("the robot must have no gripper (gripper_types=None): the null gripper hosts the F/T sensor")
    inertial = sensor_body.find("inertial")
    inertial.set("pos", array_to_string([0, 0, FT_HOUSING_LENGTH_M / 2]))
    inertial.set("mass", str(FT_HOUSING_MASS_KG))
    inertial.set(
        "diaginertia",
        array_to_string(_cylinder_inertia(FT_HOUSING_MASS_KG, FT_HOUSING_RADIUS_M, FT_HOUSING_LENGTH_M)),
    )
    names = {"housing_geom": "peg_ft_housing", "peg_body": "peg", "tip_site": "peg_tip",
             "nominal_tip_site": "peg_tip_nominal"}
    ET.SubElement(
        sensor_body,
        "geom",
        name=names["housing_geom"],
        type="cylinder",
        size=array_to_string([FT_HOUSING_RADIUS_M, FT_HOUSING_LENGTH_M / 2]),
        pos=array_to_string([0, 0, FT_HOUSING_LENGTH_M / 2]),
        rgba="0.2 0.2 0.22 1",
        group="2",
    )
    peg = ET.SubElement(sensor_body, "body", name=names["peg_body"], pos=array_to_string([0, 0, FT_HOUSING_LENGTH_M]))
    ET.SubElement(
        peg,
        "inertial",
        pos=array_to_string([0, 0, peg_length / 2]),
        mass=str(PEG_MASS_KG),
        diaginertia=array_to_string(_cylinder_inertia(PEG_MASS_KG, peg_size / 2, peg_length)),
    )
    common = {"rgba": array_to_string(PEG_RGBA), "group": "2", "friction": f"{friction} 0.005 0.0001", "condim": "3"}
    for shape in shape_names:
        name = "peg_" + shape.replace(":", "")
        names[shape] = name
        geom = shapes.get_shape(shape).peg_geom(peg_size, peg_length)
        if geom["type"] == "mesh":
            mesh_name = f"{name}_mesh"
            ET.SubElement(robot_model.asset, "mesh", name=mesh_name,
                          vertex=" ".join(f"{v:.6f}" for v in geom["vertices"].ravel()))
            ET.SubElement(peg, "geom", name=name, type="mesh", mesh=mesh_name, **common)
        else:
            ET.SubElement(peg, "geom", name=name, type=geom["type"], size=array_to_string(geom["size"]),
                          pos=array_to_string(geom["pos"]), **common)
    ET.SubElement(peg, "site", name=names["tip_site"], pos=array_to_string([0, 0, peg_length]), size="0.002",
                  rgba="1 0 0 0", group="5")
    ET.SubElement(sensor_body, "site", name=names["nominal_tip_site"],
                  pos=array_to_string([0, 0, FT_HOUSING_LENGTH_M + peg_length]), size="0.002", rgba="0 1 0 0", group="5")
    # Put robosuite's control point (grip_site, in the 'eef' child body) on the peg tip, so the
    # controller and robot0_eef_pos refer to the tip. The eef body only rotates about z.
    eef = sensor_body.find(f"./body[@name='{gripper_prefix}eef']")
    grip = eef.find(f"./site[@name='{gripper_prefix}grip_site']")
    grip.set("pos", array_to_string([0, 0, FT_HOUSING_LENGTH_M + peg_length]))
    return names
