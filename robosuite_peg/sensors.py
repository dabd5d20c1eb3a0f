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

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

DEFAULT_RGB_NOISE = 2.0
"""Default std of additive Gaussian RGB noise, 0-255 units."""

DEFAULT_DEPTH_NOISE_M = 0.001
"""Default std of additive Gaussian depth noise, m (about a Kinect's at 0.6 m)."""

DEFAULT_FT_NOISE = (0.05, 0.002)
"""Default std of additive Gaussian F/T noise: (force N, torque N m)."""


@functools.lru_cache(maxsize=8)
def _rounded_gaussian_table(sigma: float) -> np.ndarray:
    """Inverse-CDF table of ``rint(N(0, sigma))``: entry ``i`` is the integer whose CDF interval holds
    ``(i + 0.5) / 65536``. Indexing it with uniform uint16s samples the rounded Gaussian exactly, except
    that the tails beyond the 2^-16 quantile (about 4.2 sigma) are folded into the outermost values."""
    ks = np.arange(-int(np.ceil(8 * sigma)) - 1, int(np.ceil(8 * sigma)) + 2)
    cdf = np.array([0.5 * (1.0 + math.erf((k + 0.5) / (sigma * math.sqrt(2.0)))) for k in ks])
    u = (np.arange(65536) + 0.5) / 65536
    return ks[np.minimum(np.searchsorted(cdf, u), ks.size - 1)].astype(np.int16)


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
        # Rounded Gaussian noise, sampled by inverse CDF from a 65536-entry table (see
        # _rounded_gaussian_table): the same distribution as rint(N(0, sigma)) up to a 2^-16 quantile
        # resolution, at a third of the cost of drawing float normals (this runs on every frame).
        if rgb.dtype != np.uint8:
            raise ValueError(f"apply_rgb needs a uint8 image, got dtype {rgb.dtype}")
        table = _rounded_gaussian_table(self.rgb)
        noisy = table[rng.integers(0, table.size, size=rgb.shape, dtype=np.uint16)]
        noisy += rgb
        np.clip(noisy, 0, 255, out=noisy)
        return noisy.astype(np.uint8)

    def apply_depth(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a metric depth map (kept >= 0)."""
        if self.depth <= 0:
            return depth
        noisy = rng.standard_normal(size=depth.shape, dtype=np.float32)
        noisy *= np.float32(self.depth)
        noisy += depth
        return np.maximum(noisy, np.float32(0.0), out=noisy)

    def apply_ft(self, wrench: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of a 6-d wrench."""
        if self.ft[0] <= 0 and self.ft[1] <= 0:
            return wrench
        sigma = np.array([self.ft[0]] * 3 + [self.ft[1]] * 3)
        return wrench + rng.normal(0.0, 1.0, size=6) * sigma


def _norm(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` of a 1-D float array, bit for bit (numpy's own ``sqrt(v.dot(v))``), at a
    tenth of its overhead: the controller and the env take several norms per simulation step."""
    return math.sqrt(v.dot(v))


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
        self._t1 = np.zeros(3)
        self._t2 = np.zeros(3)
        self._setup_rigid()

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
        if self._rigid:
            return self._wrench_rigid()
        return self._wrench_bodies()

    def refresh(self) -> None:
        """Re-read the tool's mass properties (after its bodies' model poses or masses were edited)."""
        self._setup_rigid()

    def _setup_rigid(self) -> None:
        """Lump the welded subtree into one rigid body (mass, COM and inertia in the root body's frame).

        A subtree without joints moves as one rigid body, so one acceleration query replaces one per
        body; this runs at the simulation rate and is the task's largest per-substep Python cost.
        The lumped mass properties are read here, once: an estimator must be rebuilt after the tool's
        masses or inertias are edited (robosuite rebuilds it at every reset, via ``_setup_references``).
        """
        m, d = self.model, self.data
        bodies = [b for b in self.subtree if m.body_mass[b] > 0]
        self._rigid = bool(bodies) and all(m.body_jntnum[b] == 0 for b in self.subtree if b != self.body_id)
        self._rigid = self._rigid and m.body_jntnum[self.body_id] == 0
        if not self._rigid:
            return
        scratch = mujoco.MjData(m)  # kinematics on a copy: the live data's derived state stays consistent
        # At the model's reference configuration, not the live one: the lumped numbers are then a function of
        # the model alone (bit for bit), so an env rebuilt from the episode's XML estimates the same wrench.
        scratch.qpos[:] = m.qpos0
        mujoco.mj_kinematics(m, scratch)
        root_rot = scratch.xmat[self.body_id].reshape(3, 3)
        root_pos = scratch.xpos[self.body_id]
        masses = np.array([m.body_mass[b] for b in bodies])
        coms = np.array([root_rot.T @ (scratch.xipos[b] - root_pos) for b in bodies])
        com = masses @ coms / masses.sum()
        inertia = np.zeros((3, 3))
        for b, mb, c in zip(bodies, masses, coms, strict=True):
            rb = root_rot.T @ scratch.ximat[b].reshape(3, 3)  # body inertial frame in root frame
            r = c - com
            inertia += rb @ np.diag(m.body_inertia[b]) @ rb.T + mb * (r @ r * np.eye(3) - np.outer(r, r))
        self._com_local = com
        self._inertia_local = inertia
        self._lump_body = bodies[0]
        # Live views into MjData (its arrays are never reallocated), read at the simulation rate.
        fa, ta = self._force_adr, self._torque_adr
        self._root_pos = d.xpos[self.body_id]
        self._views = (
            d.xmat[self.body_id].reshape(3, 3),
            d.site_xmat[self.site_id].reshape(3, 3),
            d.site_xpos[self.site_id],
            d.xipos[self._lump_body],
            d.sensordata[fa : fa + 3],
            d.sensordata[ta : ta + 3],
        )

    def _wrench_rigid(self) -> np.ndarray:
        # Runs at the simulation rate: preallocated buffers and mju_cross keep it to ~10 us.
        m, d = self.model, self.data
        b, acc, vel, t1, t2 = self._lump_body, self._acc, self._vel, self._t1, self._t2
        root_rot, site_rot, site_pos, body_com, f_raw, t_raw = self._views
        com = self._root_pos + root_rot @ self._com_local
        # mjOBJ_BODY gives the motion of the body's COM (world orientation; MuJoCo's acceleration
        # carries -g). All bodies share omega and alpha; the lumped COM's acceleration is
        # a + alpha x r + omega x (omega x r).
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, b, acc, 0)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
        alpha, omega = acc[:3], vel[:3]
        r = com - body_com
        mujoco.mju_cross(t1, omega, r)
        mujoco.mju_cross(t2, omega, t1)
        mujoco.mju_cross(t1, alpha, r)
        force = self.mass * (acc[3:] + t1 + t2)
        inertia = root_rot @ self._inertia_local @ root_rot.T
        mujoco.mju_cross(t1, omega, inertia @ omega)
        mujoco.mju_cross(t2, com - site_pos, force)
        torque = t2 + inertia @ alpha + t1
        out = np.empty(6)
        out[:3] = force @ site_rot - f_raw
        out[3:] = torque @ site_rot - t_raw
        return out

    def _wrench_bodies(self) -> np.ndarray:
        """Reference implementation: Newton-Euler summed body by body (used when the subtree has joints)."""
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
