"""Sensor models: gravity/inertia-compensated 6-axis F/T, and the paper's sensor noise.

The F/T sensor is MuJoCo's ``force`` + ``torque`` sensor pair at a site between the flange and the
tool (robosuite's ``force_ee`` / ``torque_ee`` at ``ft_frame``). MuJoCo reports the wrench that the
*parent* (flange) exerts on the tool subtree, which includes the tool's weight and inertia. A real
F/T sensor is compensated for both; :class:`WrenchEstimator` does it exactly with the Newton-Euler
equation of the rigid subtree below the sensor:

    F_parent + m g + F_env = m a_com      =>      F_env = m (a_com - g) - F_parent

and the matching moment equation about the sensor origin (angular-momentum rate included), so the
estimate reads zero in free space at any pose and during any free-space motion (also on the very
first observation after a reset), and reads the environment's contact wrench when touching.
Result: force (N) and torque (N m) the *environment* exerts on the tool, in the sensor frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

DEFAULT_RGB_NOISE = 2.0
"""Default std of additive Gaussian RGB noise, 0-255 units."""

DEFAULT_DEPTH_NOISE_M = 0.001
"""Default std of additive Gaussian depth noise, m (about a Kinect's at 0.6 m)."""

DEFAULT_FT_NOISE = (0.05, 0.002)
"""Default std of additive Gaussian F/T noise: (force N, torque N m)."""


@dataclass(frozen=True)
class SensorNoise:
    """Additive Gaussian noise of each modality (the paper's 'uncertain environment', Section 2.1).

    Attributes:
        rgb: std of RGB noise in 0-255 units (applied before rounding/clipping to uint8).
        depth: std of depth noise, m.
        ft: (force std N, torque std N m).
    """

    rgb: float = DEFAULT_RGB_NOISE
    depth: float = DEFAULT_DEPTH_NOISE_M
    ft: tuple[float, float] = DEFAULT_FT_NOISE

    @classmethod
    def from_spec(cls, spec: dict | SensorNoise | str | None) -> SensorNoise:
        """Build from ``None`` (all zero), ``"default"``, a dict of the three keys, or an instance."""
        if spec is None:
            return cls(0.0, 0.0, (0.0, 0.0))
        if isinstance(spec, SensorNoise):
            return spec
        if isinstance(spec, str):
            if spec != "default":
                raise ValueError(f"sensor_noise={spec!r}: use None, 'default' or a dict with keys rgb, depth, ft")
            return cls()
        if not isinstance(spec, dict):
            raise ValueError(f"sensor_noise={spec!r}: use None, 'default' or a dict with keys rgb, depth, ft")
        unknown = set(spec) - {"rgb", "depth", "ft"}
        if unknown:
            raise ValueError(f"sensor_noise has unknown keys {sorted(unknown)}; valid keys are ['depth', 'ft', 'rgb']")
        base = cls()
        rgb = float(spec.get("rgb", base.rgb))
        depth = float(spec.get("depth", base.depth))
        ft = spec.get("ft", base.ft)
        ft = (float(ft), float(ft)) if np.isscalar(ft) else (float(ft[0]), float(ft[1]))
        for name, value in (("rgb", rgb), ("depth", depth), ("ft[0]", ft[0]), ("ft[1]", ft[1])):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"sensor_noise {name}={value!r} must be a finite standard deviation >= 0")
        return cls(rgb, depth, ft)

    def apply_rgb(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a uint8 image."""
        if self.rgb <= 0:
            return rgb
        noisy = rgb.astype(np.float32) + rng.normal(0.0, self.rgb, size=rgb.shape).astype(np.float32)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)

    def apply_depth(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a metric depth map (kept >= 0)."""
        if self.depth <= 0:
            return depth
        noisy = depth + rng.normal(0.0, self.depth, size=depth.shape).astype(np.float32)
        return np.maximum(noisy, 0.0).astype(np.float32)

    def apply_ft(self, wrench: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a 6-d wrench."""
        if self.ft[0] <= 0 and self.ft[1] <= 0:
            return wrench
        sigma = np.array([self.ft[0]] * 3 + [self.ft[1]] * 3)
        return wrench + rng.normal(0.0, 1.0, size=6) * sigma


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~40 us a call; this runs every simulation step)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class WrenchEstimator:
    """Gravity- and inertia-compensated wrench at an F/T site (see the module docstring).

    Args:
        sim: robosuite ``MjSim`` (or anything with ``.model._model`` / ``.data._data``), or a raw pair.
        site_name: the sensor site; its body is the first body of the tool subtree.
        force_sensor: name of the MuJoCo ``force`` sensor at that site.
        torque_sensor: name of the MuJoCo ``torque`` sensor at that site.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, site_name: str, force_sensor: str,
                 torque_sensor: str):
        self.model = model
        self.data = data
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name)
        if self.site_id < 0:
            raise ValueError(f"no site named {site_name!r} in the model")
        self.body_id = int(model.site_bodyid[self.site_id])
        adr = []
        for name in (force_sensor, torque_sensor):
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            if sid < 0:
                raise ValueError(f"no sensor named {name!r} in the model")
            adr.append(int(model.sensor_adr[sid]))
        self._force_adr, self._torque_adr = adr
        # Bodies of the rigid tool subtree (the site's body and its descendants, all welded).
        parent = model.body_parentid
        self.subtree = [b for b in range(model.nbody) if self._descends(b, self.body_id, parent)]
        self.mass = float(model.body_subtreemass[self.body_id])
        self._acc = np.zeros(6)
        self._vel = np.zeros(6)

    @staticmethod
    def _descends(body: int, root: int, parent: np.ndarray) -> bool:
        while body > 0:
            if body == root:
                return True
            body = parent[body]
        return root == 0

    def raw(self) -> np.ndarray:
        """The uncompensated (force, torque) MuJoCo reports, sensor frame."""
        d = self.data.sensordata
        return np.concatenate([d[self._force_adr : self._force_adr + 3], d[self._torque_adr : self._torque_adr + 3]])

    def wrench(self) -> np.ndarray:
        """(6,) force N and torque N m that the environment exerts on the tool, sensor frame, about the site."""
        m, d = self.model, self.data
        rot = d.site_xmat[self.site_id].reshape(3, 3)
        origin = d.site_xpos[self.site_id]
        # Sum over the subtree's bodies of m_i (a_i - g) and the moment about the sensor origin of those
        # plus each body's angular-momentum rate. mj_objectAcceleration returns the acceleration at
        # the body's COM; MuJoCo's cacc carries -g, so 'lin' is already a - g.
        force = np.zeros(3)
        torque = np.zeros(3)
        for b in self.subtree:
            mb = m.body_mass[b]
            if mb <= 0:
                continue
            # mjOBJ_BODY: acceleration of the body's COM, world orientation.
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, b, self._acc, 0)
            alpha, lin = self._acc[:3], self._acc[3:]
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, self._vel, 0)
            omega = self._vel[:3]
            f_b = mb * lin
            force += f_b
            # Angular-momentum rate about the body's COM, world frame: I a + w x I w.
            xi = d.ximat[b].reshape(3, 3)
            inertia = xi @ np.diag(m.body_inertia[b]) @ xi.T
            h_dot = inertia @ alpha + _cross(omega, inertia @ omega)
            torque += _cross(d.xipos[b] - origin, f_b) + h_dot
        raw = self.raw()
        # MuJoCo's sensor gives the parent's wrench on the subtree in the site frame.
        env_force = rot.T @ force - raw[:3]
        env_torque = rot.T @ torque - raw[3:]
        return np.concatenate([env_force, env_torque])
