"""Admittance arm controller, registered with robosuite's controller machinery.

After ``import robosuite_peg``:

* the composite controller type ``"ADMITTANCE"`` is registered with
  ``robosuite.controllers.composite.composite_controller.register_composite_controller``;
* the part type ``"ADMITTANCE_POSITION"`` is listed in ``robosuite.controllers.ALL_PART_CONTROLLERS``;
* :data:`CONFIG_PATH` (``admittance.json``, shipped in this package) loads with
  ``robosuite.controllers.load_composite_controller_config(controller=CONFIG_PATH)``; it holds only what
  robosuite's loader needs, every parameter's default is in :data:`PARAMETER_TABLE`
  (``robosuite_peg.controllers.parameters``);
* :func:`load_admittance_config` returns that config with overrides applied and validated.

Modules: ``admittance`` (the part controller), ``admittance_law`` (its per-tick math), ``parameters``
(the parameter table and validation), ``trajectory`` (the minimum-jerk generator).

Nothing else in robosuite changes: stock controllers and tasks behave as before.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from robosuite.controllers import PART_CONTROLLER_INFO, controller_factory
from robosuite.controllers.composite.composite_controller import CompositeController, register_composite_controller

from robosuite_peg.controllers.admittance import PARAMETERS, PART_TYPE, AdmittanceController, validate_config
from robosuite_peg.controllers.parameters import PARAMETER_TABLE, Parameter
from robosuite_peg.controllers.trajectory import MinJerkTrajectory

COMPOSITE_TYPE = "ADMITTANCE"
"""Composite-controller type name (the top-level ``"type"`` of the JSON config)."""

CONFIG_PATH = str(Path(__file__).with_name("admittance.json"))
"""Path of the packaged composite controller config."""

PART_CONTROLLER_INFO.setdefault(PART_TYPE, "Admittance control with minimum-jerk set-point (Position)")


@register_composite_controller
class AdmittanceCompositeController(CompositeController):
    """``BASIC``-like composite controller that builds ``ADMITTANCE_POSITION`` arm parts.

    robosuite 1.5 creates arm part controllers from a hard-coded if-chain
    (``controllers/parts/controller_factory.py::arm_controller_factory``); composite controllers are
    the registered seam, so this class builds our part itself and hands every other part to
    robosuite's factory unchanged.
    """

    name = COMPOSITE_TYPE

    def update_state(self):
        """Stock ``update_state`` (each arm's origin = its ``{prefix}{arm}_center`` site) with cached ids.

        robosuite calls it twice per simulation step and looks the site up by name each time.
        """
        cache = getattr(self, "_center_sites", None)
        if cache is None or cache[0] is not self.sim.data._data:
            ids = {}
            for arm in self.arms:
                c = self.part_controllers[arm]
                ids[arm] = self.sim.model.site_name2id(f"{c.naming_prefix}{c.part_name}_center")
            cache = self._center_sites = (self.sim.data._data, ids)
        d = cache[0]
        for arm, sid in cache[1].items():
            self.part_controllers[arm].update_origin(np.array(d.site_xpos[sid]), d.site_xmat[sid].reshape(3, 3).copy())

    def _init_controllers(self):
        for part_name, params in self.part_controller_config.items():
            if params["type"] == PART_TYPE:
                self.part_controllers[part_name] = AdmittanceController(**params)
            else:
                self.part_controllers[part_name] = controller_factory(
                    part_name=part_name, controller_type=params["type"], controller_params=params
                )


def load_admittance_config(robot: str = "UR5e", **overrides) -> dict:
    """The packaged admittance composite config, with arm-part ``overrides`` applied.

    Args:
        robot: robosuite robot name; only single-arm robots are supported.
        **overrides: any key of :data:`PARAMETER_TABLE` (keys left out take its defaults).

    Returns:
        A composite controller config for ``robosuite.make(..., controller_configs=...)``.

    Raises:
        ValueError: for an unknown key, a non-positive gain or mismatched dimensions (the key is named).
    """
    from robosuite.controllers import load_composite_controller_config
    from robosuite.robots import ROBOT_CLASS_MAPPING

    if robot not in ROBOT_CLASS_MAPPING:
        raise ValueError(f"unknown robot {robot!r}; valid robots are {sorted(ROBOT_CLASS_MAPPING)}")
    config = copy.deepcopy(load_composite_controller_config(controller=CONFIG_PATH))
    arm = config["body_parts"]["right"]
    arm.update(overrides)
    validate_config(arm)
    return config


__all__ = [
    "AdmittanceCompositeController",
    "AdmittanceController",
    "COMPOSITE_TYPE",
    "CONFIG_PATH",
    "MinJerkTrajectory",
    "PARAMETERS",
    "PARAMETER_TABLE",
    "PART_TYPE",
    "Parameter",
    "load_admittance_config",
    "validate_config",
]
