"""A trained policy as one graph from the robot's raw inputs to the action, exported to ONNX.

``export_policy(run, out)`` writes ``out`` (ONNX): inputs ``rgb`` (1, H, W, 3) uint8 (upright, as the task
returns it), ``depth`` (1, H, W, 1) float32 m, ``peg_pose`` (1, 6) and ``ft`` (1, 6) float32 (the task's
observations of the same names); output ``action`` (1, A) float32 in [-1, 1], the policy's deterministic
(mean) action. The graph is :class:`DeployedPolicy`: the frozen fusion encoder with its preprocessing, the
state's assembly (the code, the scaled F/T, the hole head's estimate relative to the tip reading for
``fusion_hole``) and the SAC actor, so a robot runs it without Python, torch or this package.

Nothing privileged is in it: the states it exports read only the camera, the robot's pose reading and the F/T
sensor (``privileged`` is refused). Metadata props: ``format``, ``state``, ``condition``, ``recipe``, the
encoder's and the policy's SHA-256, ``image_convention`` (rows top to bottom), ``inputs``, ``action_dim``.
:class:`OnnxPolicy` runs the file with onnxruntime on the task's observation dict.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch

from robosuite_peg.fusion.preprocess import FORCE_SCALE_N, TORQUE_SCALE_NM

EXPORT_FORMAT = "robosuite_peg.policy.onnx/1"
INPUTS = ("rgb", "depth", "peg_pose", "ft")
OPSET = 18
EXPORTABLE_STATES = ("fusion", "fusion_no_ft", "vision_ft", "fusion_hole", "fusion_hole_yaw", "fusion_hole_no_ft",
                     "fusion_hole_yaw_no_ft", "pose_ft")
"""States a robot can compute (camera, pose reading, F/T): ``privileged`` reads the true hole and tip."""


class DeployedPolicy(torch.nn.Module):
    """Raw inputs (batched, as in :data:`INPUTS`) -> deterministic action; the same numbers as the SAC run's
    state env followed by ``model.predict(obs, deterministic=True)``.

    Args:
        actor: the SB3 SAC actor (``model.actor``); its action space must be [-1, 1] (the task's).
        state: the run's state name.
        encoder: the frozen fusion encoder (states with an encoder), else ``None``.
        hole: for ``fusion_hole``: ``{"base_rot": (3, 3), "base_pos": (3,), "target_z": float, "scale": float}``,
            the robot's mounting (base frame to world), the hole target's fixed height and the offset's scale.
        lowdim: for ``pose_ft``: ``{"center": (3,), "scale": float}`` of :class:`~robosuite_peg.rl.states.PoseFTObservation`.
    """

    def __init__(self, actor, state: str, encoder=None, hole: dict | None = None, lowdim: dict | None = None):
        super().__init__()
        self.actor, self.state, self.encoder = actor, state, encoder
        self.register_buffer("ft_scale", torch.tensor([FORCE_SCALE_N] * 3 + [TORQUE_SCALE_NM] * 3, dtype=torch.float32))
        self.with_ft = not state.endswith("no_ft")
        self.hole = hole is not None
        self.hole_yaw = state.startswith("fusion_hole_yaw")
        if hole is not None:
            self.register_buffer("base_rot", torch.as_tensor(np.asarray(hole["base_rot"]), dtype=torch.float32))
            self.register_buffer("base_pos", torch.as_tensor(np.asarray(hole["base_pos"]), dtype=torch.float32))
            self.target_z, self.hole_scale = float(hole["target_z"]), float(hole["scale"])
        if lowdim is not None:
            self.register_buffer("center", torch.as_tensor(np.asarray(lowdim["center"]), dtype=torch.float32))
            self.pos_scale = float(lowdim["scale"])

    def state_vector(self, rgb, depth, peg_pose, ft):
        """The policy state of the run (what its state env returns) from raw inputs."""
        ft_scaled = ft / self.ft_scale
        if self.encoder is None:  # pose_ft
            return torch.cat([(peg_pose[:, :3] - self.center) / self.pos_scale, peg_pose[:, 3:6], ft_scaled], dim=1)
        batch = {"rgb": rgb.permute(0, 3, 1, 2).float() / 255.0, "depth": depth.permute(0, 3, 1, 2), "pose": peg_pose}
        code = self.encoder(batch)
        parts = [code]
        if self.with_ft:
            parts.append(ft_scaled)
        if self.hole:
            tip = peg_pose[:, :3] @ self.base_rot.T + self.base_pos
            pose = self.encoder.hole_pose(code, tip[:, :2])
            target = torch.cat([pose[:, :2], torch.full_like(pose[:, :1], self.target_z)], dim=1)
            parts.append((tip - target) / self.hole_scale)
            if self.hole_yaw:
                parts.append(pose[:, 2:3] - peg_pose[:, 5:6])
        return torch.cat(parts, dim=1)

    def forward(self, rgb, depth, peg_pose, ft):
        return self.actor(self.state_vector(rgb, depth, peg_pose, ft), deterministic=True)


def deployed_policy(run_dir: str | Path, checkpoint: str = "final") -> tuple[DeployedPolicy, dict]:
    """The :class:`DeployedPolicy` of a SAC run (CPU, eval mode) and its metadata."""
    from robosuite_peg.fusion.checkpoint import load_encoder
    from robosuite_peg.rl.evaluate import SACAgent
    from robosuite_peg.rl.states import POS_SCALE_M, WORKSPACE_CENTER_BASE_M, get_state
    from robosuite_peg.rl.train import file_sha256

    agent = SACAgent(run_dir, device="cpu", checkpoint=checkpoint)
    state = agent.state
    if state not in EXPORTABLE_STATES:
        raise ValueError(f"state {state!r} cannot be exported: it reads what a robot does not have; exportable states "
                         f"are {list(EXPORTABLE_STATES)}")
    model = agent.model
    space = model.action_space
    if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        raise ValueError(f"the policy's action space is [{space.low}, {space.high}], not [-1, 1]")
    encoder = load_encoder(agent.encoder, device="cpu") if get_state(state).needs_encoder else None
    hole = lowdim = None
    if state.startswith("fusion_hole"):
        hole = {**_mounting(agent), "scale": POS_SCALE_M}
    if state == "pose_ft":
        lowdim = {"center": list(WORKSPACE_CENTER_BASE_M), "scale": POS_SCALE_M}
    policy = DeployedPolicy(model.actor, state, encoder, hole=hole, lowdim=lowdim).eval()
    run = Path(run_dir)
    meta = {"format": EXPORT_FORMAT, "state": state, "condition": agent.condition, "recipe": agent.config.recipe,
            "checkpoint": checkpoint, "policy_sha256": file_sha256(run / ("policy.zip" if checkpoint == "final" else "best/best_model.zip")),
            "encoder_sha256": None if agent.encoder is None else file_sha256(agent.encoder),
            "image_convention": "opencv (rows top to bottom: the task's upright images)",
            "inputs": json.dumps({"rgb": "uint8 (1,H,W,3)", "depth": "float32 m (1,H,W,1)", "peg_pose": "float32 (1,6)",
                                  "ft": "float32 N, N m (1,6)"}),
            "action_dim": str(int(space.shape[0]))}
    return policy, meta


def _mounting(agent) -> dict:
    """The robot's mounting (base frame -> world) and the hole target's height, read from the run's task."""
    env = agent.make_env(peg_shape=agent.shape, condition=agent.condition, **agent.task_kwargs)
    try:
        env.reset(seed=0)
        task = env.unwrapped.robosuite_env
        d = task.sim.data
        return {"base_rot": d.body_xmat[task._base_body].reshape(3, 3).tolist(),
                "base_pos": d.body_xpos[task._base_body].tolist(), "target_z": float(task.hole_target_pos[2])}
    finally:
        env.close()


def example_inputs(height: int = 128, width: int = 128) -> tuple[torch.Tensor, ...]:
    """Batch-1 inputs of the right dtypes and shapes (zeros; the export traces with them)."""
    return (torch.zeros(1, height, width, 3, dtype=torch.uint8), torch.full((1, height, width, 1), 0.5),
            torch.zeros(1, 6), torch.zeros(1, 6))


def export_policy(run_dir: str | Path, out: str | Path, checkpoint: str = "final", fmt: str = "onnx") -> dict:
    """Export a SAC run's policy (see the module docstring); returns the metadata written into the file."""
    import onnx

    if fmt != "onnx":
        raise ValueError(f"format={fmt!r}; valid formats are ['onnx']")
    policy, meta = deployed_policy(run_dir, checkpoint)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with torch.no_grad(), warnings.catch_warnings():
        # The encoder's preprocessing builds its constants with torch.as_tensor: the tracer warns that they are
        # constants in the graph, which they are (the checkpoint's pose statistics).
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(policy, example_inputs(), str(tmp), input_names=list(INPUTS), output_names=["action"],
                          opset_version=OPSET, dynamo=False)
    graph = onnx.load(str(tmp))
    for key, value in meta.items():
        prop = graph.metadata_props.add()
        prop.key, prop.value = key, "" if value is None else str(value)
    onnx.save(graph, str(tmp))
    tmp.replace(out)
    return meta


class OnnxPolicy:
    """An exported policy run by onnxruntime (CPU, one thread by default) on the task's observations.

    ``policy(obs)`` with the task's observation dict (``workspace_image``, ``workspace_depth``, ``peg_pose``,
    ``ft``) returns the action, (A,) float32. The images upright, as the Gymnasium env's dict observations are;
    a robosuite env's own dict follows ``macros.IMAGE_CONVENTION`` (upside down by default): pass it through
    :func:`robosuite_peg.environments.observations.upright_images` with the env's ``image_convention`` first."""

    def __init__(self, path: str | Path, threads: int = 1):
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = int(threads)
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.inputs = tuple(i.name for i in self.session.get_inputs())
        """The graph's inputs: :data:`INPUTS`, less the images for ``pose_ft`` (the exporter drops unread inputs)."""

    def run(self, rgb, depth, peg_pose, ft) -> np.ndarray:
        feeds = {"rgb": (rgb, np.uint8), "depth": (depth, np.float32), "peg_pose": (peg_pose, np.float32), "ft": (ft, np.float32)}
        return self.session.run(["action"], {k: np.asarray(feeds[k][0], dtype=feeds[k][1])[None] for k in self.inputs})[0][0]

    def __call__(self, obs: dict) -> np.ndarray:
        return self.run(obs["workspace_image"], obs["workspace_depth"], obs["peg_pose"], obs["ft"])


def check_export(run_dir: str | Path, onnx_path: str | Path, episodes: int = 2, seed: int = 0,
                 checkpoint: str = "final", horizon: int | None = None) -> dict:
    """Run ``episodes`` evaluation episodes twice, once acting with the SAC run (its state env and
    ``model.predict``), once with the ONNX file on the raw observations, and compare.

    Returns ``{"max_abs_diff"`` (the largest action difference over every observation of the SAC episodes, the
    ONNX graph fed the same raw observation), ``"torch_outcomes"``, ``"onnx_outcomes"`` (per episode),
    ``"same_outcomes"``, ``"steps"``}. The episodes are the evaluator's (:func:`~robosuite_peg.rl.evaluate.episode_seed`
    of scenario ``random``).
    """
    from robosuite_peg.rl.evaluate import EVAL_HORIZON, SACAgent, episode_seed

    agent = SACAgent(run_dir, device="cpu", checkpoint=checkpoint)
    onnx_policy = OnnxPolicy(onnx_path)
    env = agent.make_env(peg_shape=agent.shape, horizon=horizon or EVAL_HORIZON, condition=agent.condition,
                         **agent.task_kwargs)
    raw = env.env  # the dict task env under the state wrapper (its observation() turns a dict into the state)
    result = {"max_abs_diff": 0.0, "torch_outcomes": [], "onnx_outcomes": [], "steps": 0}
    try:
        for i in range(episodes):
            for actor in ("torch", "onnx"):
                obs, _ = raw.reset(seed=episode_seed(seed, "random", i))
                info = {"outcome": "failure"}
                done = False
                while not done:
                    a_onnx = onnx_policy(_as_dict(obs))
                    if actor == "torch":
                        a_torch = agent.model.predict(env.observation(obs), deterministic=True)[0]
                        result["max_abs_diff"] = max(result["max_abs_diff"], float(np.abs(a_torch - a_onnx).max()))
                        result["steps"] += 1
                    obs, _, terminated, truncated, info = raw.step(a_torch if actor == "torch" else a_onnx)
                    done = terminated or truncated
                result[f"{actor}_outcomes"].append(info["outcome"])
    finally:
        env.close()
    result["same_outcomes"] = result["torch_outcomes"] == result["onnx_outcomes"]
    return result


def _as_dict(obs) -> dict:
    """The observation dict the graph reads: a dict env's as it is; the flat ``(peg_pose, ft)`` of ``pose_ft``'s env
    as its two keys (its graph has no image inputs)."""
    if isinstance(obs, dict):
        return obs
    return {"workspace_image": None, "workspace_depth": None, "peg_pose": obs[:6], "ft": obs[6:12]}
