"""Training, evaluation, linear probes and checkpoints of the fusion network.

``train_fusion(data_dir, run_dir, config)`` writes into ``run_dir``:

* ``config.json``: the resolved :class:`TrainConfig`, the architecture and the dataset it used, with the
  dataset's task ``condition`` and explicit ``task_kwargs`` (from its manifest);
* ``last.pt`` every epoch (model, optimiser, history: what ``resume=True`` continues from) and
  ``fusion.pt``, the best epoch on the test split (model weights, architecture, preprocessing
  stats, the dataset's ``condition`` and ``task_kwargs``): the frozen encoder the RL stage loads with
  :func:`load_encoder`;
* ``metrics.json``: test-split losses of the best epoch (the paper's Table 1 analogue), the history,
  and linear probes of the frozen code (tip-to-target offset, contact, and the hole's position: see
  :func:`linear_probes`);
* ``loss_curves.png`` (Fig. 5 analogue), ``predictions.png`` (current / true next / predicted next
  RGB and depth), and TensorBoard scalars under ``tb/``.

With ``TrainConfig.hole_weight > 0`` an auxiliary linear head (:class:`HoleHead`) learns the hole's world (x, y)
from the code, its loss ``hole`` in the history and the total; ``fusion.pt`` keeps the head (``hole_head``: the
frozen encoder loads it, and the ``fusion_hole`` policy state reads its estimate) and ``metrics.json``'s probe its
test error (``hole_head_rmse_mm``). With ``TrainConfig.hole_target="aim"`` the head learns the *aim point* instead
(:func:`aim_labels`): the hole less the episode's in-hand offset, so that the ``fusion_hole`` state (the nominal
tip minus the estimate) reads the *true* tip's offset from the hole; the probe reports every head's error against
both (``hole_head_rmse_mm``, ``aim_rmse_mm``). With ``TrainConfig.hole_target="relative"`` the head learns the hole
relative to the peg (:func:`relative_labels`: the hole less the true tip, both in the one picture, so that a camera
that moved shifts them alike); ``fusion.pt`` records the target (``hole_target``) and the served estimate is the
nominal tip plus the head's output, the aim point again. ``TrainConfig.init_from`` warm-starts a run from another
run's weights.

Checkpoints (:mod:`robosuite_peg.fusion.checkpoint`, the serving side this trainer imports) hold only
tensors and plain Python values, so they load with ``torch.load(path, weights_only=True)``. A checkpoint
written before the ``condition`` field existed counts as ``"paper"`` (the only condition there was).

The network's action input is the dataset's ``action``: the executed 3-D translation of the peg tip
(paper Section 2.2.3). Under the ``tight`` condition's 4-D action space the yaw increment is not an
input of the fusion network (the pose input carries the resulting yaw).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from robosuite_peg.fusion.checkpoint import (  # noqa: F401  (re-exported: the old import names keep working)
    CHECKPOINT_FORMAT,
    LEGACY_CONDITION,
    FrozenEncoder,
    build_model,
    check_condition,
    checkpoint_condition,
    load_encoder,
    read_checkpoint,
    resolve_device,
    save_checkpoint,
)
from robosuite_peg.fusion.labels import (  # noqa: F401  (re-exported)
    aim_labels,
    head_labels,
    hole_head_for,
    nominal_tip_xy,
    relative_labels,
    robot_base_xy,
)
from robosuite_peg.fusion.model import (  # noqa: F401  (HoleHead re-exported: it used to live here)
    ARCH_VERSION,
    CODE_DIM,
    HOLE_LOSS_KEY,
    LOSS_KEYS,
    ArchConfig,
    FusionModel,
    HoleHead,
    fusion_losses,
)
from robosuite_peg.fusion.plots import plot_curves, plot_predictions  # noqa: F401  (re-exported: they used to live here)
from robosuite_peg.fusion.preprocess import PREPROCESS_VERSION, pose_stats, preprocess
from robosuite_peg.fusion.probes import (  # noqa: F401  (re-exported: they used to live here)
    HOLE_RIDGE_ALPHA,
    HOLE_STATIC_STD_M,
    HOLE_STATIC_YAW_STD_RAD,
    head_probe,
    hole_probe,
    linear_probes,
    ridge_fit,
    ridge_head_state,
    ridge_predict,
    yaw_defined,
    yaw_probe,
)

logger = logging.getLogger(__name__)
_head_probe = head_probe  # the old private name (tests, scripts)

HOLE_TARGETS = ("hole", "aim", "relative")
"""What the hole head can learn (``TrainConfig.hole_target``)."""
HOLE_FITS = ("sgd", "ridge")
"""How the served hole head is fitted (``TrainConfig.hole_fit``)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (saved in ``config.json`` beside the checkpoints)."""

    epochs: int = 20
    """Maximum epochs."""
    batch_size: int = 32
    """Samples per optimiser step."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    patience: int = 5
    """Early stopping: stop after this many epochs without a better test loss."""
    seed: int = 0
    """Seed of initialisation and batch order."""
    device: str = "auto"
    """``auto`` (CUDA when available), ``cpu`` or ``cuda``."""
    num_workers: int = 0
    """DataLoader worker processes."""
    rgb_weight: float = 1.0
    """Weight of the RGB loss in the total."""
    depth_weight: float = 1.0
    """Weight of the depth loss in the total."""
    pose_weight: float = 1.0
    """Weight of the pose loss in the total."""
    max_batches: int | None = None
    """Cap on training batches per epoch (``None``: the whole split); for smoke tests."""
    hole_weight: float = 0.0
    """Weight of an auxiliary, supervised hole loss (``0``: the paper's self-supervised network). ``> 0`` trains a
    linear head from the 128-d code to the hole's world (x, y) (the dataset's ``hole_pose``, standardised with
    the training split) jointly with the decoders, MSE in those units: the code must then carry where the hole
    is, linearly, which the next-frame losses alone teach it only coarsely (a departure from the paper, for
    conditions whose hole moves; needs a dataset in which it does)."""
    hole_target: str = "hole"
    """What the hole head learns: ``"hole"``, the hole's world (x, y[, yaw]); ``"aim"``, the world (x, y) the robot's
    *nominal* tip must reach for its true tip to be over the hole (:func:`aim_labels`: the hole less the in-hand
    offset, which the camera sees, the peg and the hole in one picture, and the tip reading does not); ``"relative"``,
    the hole less the true tip (:func:`relative_labels`), which a camera that moved leaves alone: the served estimate
    (the nominal tip plus it) is the aim point."""
    hole_fit: str = "sgd"
    """The hole head ``fusion.pt`` serves: ``"sgd"``, the best epoch's head as trained jointly with the encoder;
    ``"ridge"``, refitted after training by closed-form ridge regression (:func:`ridge_head_state`) on the best
    epoch's frozen code of the training split (the least-squares head of that code; the joint head lags the moving
    code). ``metrics.json``'s probe then reports the joint head's test error as ``hole_head_sgd_rmse_mm``."""
    init_from: str | None = None
    """Warm start: the model's and the hole head's weights from this ``fusion.pt`` (same architecture; a head
    only if it has the same outputs); the optimiser starts afresh. ``None``: initialised from ``seed``."""
    torch_threads: int | None = None
    """Torch CPU threads while training (``None``: torch's default, one per core). ``1`` beside another busy process
    on a small machine: two threads sharing one core wait for each other at every operation (docs/performance.md,
    the trap at its end). A runtime knob: it is left out of :meth:`to_dict`, so a study's hash does not see it."""

    def __post_init__(self):
        for name in ("epochs", "batch_size", "patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name}={value!r} must be an integer >= 1")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr={self.lr!r} must be > 0")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device={self.device!r}; valid devices are ['auto', 'cpu', 'cuda']")
        for name in ("rgb_weight", "depth_weight", "pose_weight", "weight_decay", "hole_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be a finite number >= 0")
        if self.hole_target not in HOLE_TARGETS:
            raise ValueError(f"hole_target={self.hole_target!r}; valid targets are {list(HOLE_TARGETS)}")
        if self.hole_fit not in HOLE_FITS:
            raise ValueError(f"hole_fit={self.hole_fit!r}; valid fits are {list(HOLE_FITS)}")
        for name, default in (("hole_target", "hole"), ("hole_fit", "sgd")):
            if getattr(self, name) != default and self.hole_weight <= 0:
                raise ValueError(f"{name}={getattr(self, name)!r} needs the hole head: set hole_weight > 0 (it is 0)")
        if self.torch_threads is not None and (isinstance(self.torch_threads, bool) or not isinstance(self.torch_threads, int)
                                               or self.torch_threads < 1):
            raise ValueError(f"torch_threads={self.torch_threads!r} must be None or an integer >= 1")
        if self.init_from is not None and not Path(self.init_from).is_file():
            raise ValueError(f"init_from={self.init_from!r} is not a file (give a run's fusion.pt)")

    def to_dict(self) -> dict:
        """The fields, less ``hole_target``, ``hole_fit`` and ``init_from`` at their defaults (a study's or a
        pipeline's config hash from before they existed stays the same, so those runs still resume) and less the
        runtime ``torch_threads``."""
        return {k: v for k, v in asdict(self).items() if k != "torch_threads"
                and (k, v) not in (("hole_target", "hole"), ("hole_fit", "sgd"), ("init_from", None))}

    @property
    def weights(self) -> dict[str, float]:
        return {"rgb": self.rgb_weight, "depth": self.depth_weight, "pose": self.pose_weight}


# ---------------------------------------------------------------------------------------- training


def _batches(loader, device, stats, scale):
    for batch in loader:
        raw = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        yield raw, preprocess(raw, stats, scale)


def _losses(model: FusionModel, raw, x, weights, head: HoleHead | None, hole_weight: float,
            base_xy: torch.Tensor | None = None, hole_target: str = "hole") -> dict[str, torch.Tensor]:
    """:func:`fusion_losses`, plus the auxiliary hole loss (added to ``total`` with ``hole_weight``) with a head
    (against the :func:`head_labels` of ``hole_target``; ``"hole"`` with a ``base_xy``: the aim point)."""
    out = model(x)
    losses = fusion_losses(out, x, weights)
    if head is not None:
        if hole_target == "hole" and base_xy is not None:
            hole_target = "aim"
        target = head_labels(hole_target, raw["hole_pose"], raw["pose"], raw["target_offset"], base_xy)
        losses[HOLE_LOSS_KEY] = head.loss(out["code"], target, yaw_defined(raw["shape"]) if "shape" in raw else None)
        losses["total"] = losses["total"] + hole_weight * losses[HOLE_LOSS_KEY]
    return losses


@torch.no_grad()
def evaluate(model: FusionModel, loader, device, stats, scale, weights, head: HoleHead | None = None,
             hole_weight: float = 0.0, base_xy: torch.Tensor | None = None, hole_target: str = "hole") -> dict[str, float]:
    """Mean losses over ``loader`` (sample-weighted); with a ``head``, the hole loss too."""
    model.eval()
    keys = LOSS_KEYS + ((HOLE_LOSS_KEY,) if head is not None else ())
    sums = dict.fromkeys(keys, 0.0)
    n = 0
    for raw, x in _batches(loader, device, stats, scale):
        losses = _losses(model, raw, x, weights, head, hole_weight, base_xy, hole_target)
        b = x["rgb"].shape[0]
        for k in keys:
            sums[k] += float(losses[k]) * b
        n += b
    return {k: v / max(n, 1) for k, v in sums.items()}


@torch.no_grad()
def codes_and_labels(encoder: FrozenEncoder, dataset, batch_size: int = 64) -> tuple[np.ndarray, dict]:
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    codes, labels = [], {"target_offset": [], "contact": [], "hole_pose": [], "shape": [], "pose": []}
    for batch in loader:
        codes.append(encoder(batch).cpu().numpy())
        for k, v in labels.items():
            v.append(batch[k].numpy())
    return np.concatenate(codes), {k: np.concatenate(v) for k, v in labels.items()}


def dataset_condition(dataset) -> tuple[str, dict]:
    """``(condition, task_kwargs)`` a dataset was collected under (its manifest's config; older ones: paper)."""
    config = dataset.manifest.get("config", {})
    return str(config.get("condition", LEGACY_CONDITION)), dict(config.get("task_kwargs") or {})


def _open_dataset(data_dir: str | Path, condition: str | None, task_kwargs: dict | None):
    """The train and test splits and the dataset's ``{"condition", "task_kwargs"}``, checked against what was asked."""
    from robosuite_peg.data import load_dataset

    train_set, test_set = load_dataset(data_dir, "train"), load_dataset(data_dir, "test")
    if len(train_set) == 0 or len(test_set) == 0:
        raise ValueError(f"dataset {data_dir} has {len(train_set)} train and {len(test_set)} test samples; both must be > 0")
    data_condition, data_task_kwargs = dataset_condition(train_set)
    if condition is not None and condition != data_condition:
        raise ValueError(f"dataset {data_dir} was collected under condition {data_condition!r}, not {condition!r} "
                         f"(drop --condition, or collect a dataset with --condition {condition})")
    if task_kwargs is not None and json.loads(json.dumps(task_kwargs)) != data_task_kwargs:
        raise ValueError(f"dataset {data_dir} was collected with task kwargs {data_task_kwargs}, not {task_kwargs}")
    return train_set, test_set, {"condition": data_condition, "task_kwargs": data_task_kwargs}


def _resume_from(last: Path, run: Path, resolved: dict, data_dir, head, config, device, scale, tag) -> dict:
    """The state of an interrupted run from ``last.pt`` (same settings and condition checked); ``fusion.pt`` rewritten
    from it. Returns ``{"model", "optimizer", "history", "best", "best_epoch", "best_head", "stats", "rng_state"}``."""
    ckpt = read_checkpoint(last)
    # Extending the run (more epochs, other patience, device, loader workers or threads) is allowed.
    free = ("epochs", "patience", "device", "num_workers", "torch_threads")
    # A run from before the hole loss existed was one without it.
    same = {k: v for k, v in {"hole_weight": 0.0, "hole_target": "hole", "hole_fit": "sgd", "init_from": None,
                              **ckpt.get("resolved", {}).get("train", {})}.items() if k not in free}
    if same != {k: v for k, v in resolved["train"].items() if k not in free} or {"use_pose": True, "use_skips": True, **ckpt["arch"]} != resolved["arch"]:
        raise ValueError(f"{last} was trained with other settings; resume with the same ones or use another --out")
    if ckpt.get("condition", tag["condition"]) != tag["condition"]:
        raise ValueError(f"{last} was trained on a dataset of condition {ckpt['condition']!r}, but {data_dir} is of "
                         f"condition {tag['condition']!r}; use another --out")
    model = build_model(ckpt).to(device)
    if head is not None:
        head.load_state_dict(ckpt["hole_head"])
    optimizer = torch.optim.Adam([*model.parameters(), *(head.parameters() if head is not None else ())],
                                 lr=config.lr, weight_decay=config.weight_decay)
    optimizer.load_state_dict(ckpt["optimizer"])
    history, best_epoch = ckpt["history"], ckpt["best_epoch"]
    if best_epoch >= 0 and "best_model" in ckpt:
        # fusion.pt is rewritten from last.pt, which is the one written last: a crash between the
        # two writes cannot leave fusion.pt describing another epoch than best_epoch.
        best_model = FusionModel(model.arch)
        best_model.load_state_dict(ckpt["best_model"])
        save_checkpoint(run / "fusion.pt", best_model, ckpt["stats"], scale,
                        {"epoch": best_epoch, "test_losses": next(h["test"] for h in history if h["epoch"] == best_epoch),
                         **_head_extra(ckpt.get("best_hole_head"), config.hole_target), **tag})
    return {"model": model, "optimizer": optimizer, "history": history, "best": ckpt["best"], "best_epoch": best_epoch,
            "best_head": ckpt.get("best_hole_head"), "stats": ckpt["stats"], "rng_state": ckpt.get("shuffle_rng")}


def _train_epoch(model, loader, device, stats: dict, scale: float, config, head, optimizer, keys, epoch: int,
                 progress: bool, base_xy: torch.Tensor | None = None) -> tuple[dict, int]:
    """One pass over ``loader`` (at most ``config.max_batches`` batches); returns the mean of each loss over the
    samples and their number."""
    n_batches = len(loader) if config.max_batches is None else min(len(loader), config.max_batches)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_batches, desc=f"epoch {epoch}/{config.epochs}", unit="batch", leave=False)
    model.train()
    t0 = time.perf_counter()
    sums, n = dict.fromkeys(keys, 0.0), 0
    for i, (raw, x) in enumerate(_batches(loader, device, stats, scale)):
        if i >= n_batches:
            break
        losses = _losses(model, raw, x, config.weights, head, config.hole_weight, base_xy, config.hole_target)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()
        b = x["rgb"].shape[0]
        for k in keys:
            sums[k] += float(losses[k].detach()) * b
        n += b
        if bar:
            bar.update(1)
            bar.set_postfix(loss=f"{float(losses['total'].detach()):.4f}", sps=f"{n / (time.perf_counter() - t0):.0f}")
    if bar:
        bar.close()
    return {k: v / max(n, 1) for k, v in sums.items()}, n


def _log_epoch(writer, epoch: int, config, train_losses: dict, test_losses: dict, with_hole: bool, n: int,
               seconds: float, progress: bool) -> None:
    """The epoch's losses to TensorBoard (and the log); ``ValueError`` if they diverged."""
    for split, losses in (("train", train_losses), ("test", test_losses)):
        for k, v in losses.items():
            writer.add_scalar(f"{split}/{k}", v, epoch)
    if not all(math.isfinite(v) for v in train_losses.values()) or not math.isfinite(test_losses["total"]):
        raise ValueError(f"epoch {epoch} diverged (train {train_losses}, test {test_losses}); "
                         "lower --lr or check the dataset")
    if progress:
        logger.info("epoch %d/%d: train %.4f  test %.4f (rgb %.4f depth %.4f pose %.4f%s)  %.0f samples/s", epoch,
                    config.epochs, train_losses["total"], test_losses["total"], test_losses["rgb"],
                    test_losses["depth"], test_losses["pose"],
                    f" hole {test_losses[HOLE_LOSS_KEY]:.4f}" if with_hole else "", n / seconds)


def _initial_pose_stats(train_set, labels: dict | None) -> dict:
    """Pose standardisation from the training split (no images read: labels only)."""
    frames = torch.as_tensor((labels or train_set.labels())["pose"], dtype=torch.float32)
    stats = pose_stats(frames)
    if not all(math.isfinite(v) for v in stats["pose_mean"] + stats["pose_std"]):
        raise ValueError(f"pose statistics of {len(frames)} training samples are not finite: {stats}")
    return stats


def _loaders(train_set, test_set, config, rng_state):
    """``(shuffle generator, train loader, test loader)``; a resumed run's generator state continues its shuffling."""
    gen = torch.Generator().manual_seed(config.seed)
    if rng_state is not None:
        gen.set_state(rng_state)  # the resumed epochs shuffle as the uninterrupted run would
    train_loader = DataLoader(train_set, batch_size=config.batch_size, shuffle=True, generator=gen,
                              num_workers=config.num_workers, drop_last=len(train_set) > config.batch_size)
    test_loader = DataLoader(test_set, batch_size=64, shuffle=False, num_workers=config.num_workers)
    return gen, train_loader, test_loader


def train_fusion(data_dir: str | Path, run_dir: str | Path, config: TrainConfig | None = None,
                 arch: ArchConfig | None = None, resume: bool = False, progress: bool = True,
                 condition: str | None = None, task_kwargs: dict | None = None) -> dict:
    """Train on ``data_dir``'s train split, early-stop on its test split, write ``run_dir`` (module docstring); returns
    the metrics written to ``metrics.json``.

    ``condition``, ``task_kwargs``: what the dataset must have been collected under (``None``: whatever it was;
    ``ValueError`` otherwise); the dataset's own values are recorded in ``config.json`` and ``fusion.pt`` either way.
    ``config.torch_threads`` holds for the call only: the process's thread count is restored after it.
    """
    config = config or TrainConfig()
    if config.torch_threads is None:
        return _train_fusion(data_dir, run_dir, config, arch, resume, progress, condition, task_kwargs)
    before = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        return _train_fusion(data_dir, run_dir, config, arch, resume, progress, condition, task_kwargs)
    finally:
        torch.set_num_threads(before)


def _train_fusion(data_dir, run_dir, config: TrainConfig, arch, resume, progress, condition, task_kwargs) -> dict:
    arch = arch or ArchConfig()
    run = Path(run_dir)
    if run.exists() and not run.is_dir():
        raise ValueError(f"--out {run} is a file; give a directory for the run")
    run.mkdir(parents=True, exist_ok=True)
    device = resolve_device(config.device)
    train_set, test_set, tag = _open_dataset(data_dir, condition, task_kwargs)
    scale = train_set.action_scale_m
    resolved = {"train": asdict(config), "arch": arch.to_dict(), "data": str(Path(data_dir).resolve()),
                "train_samples": len(train_set), "test_samples": len(test_set), "device": str(device),
                "arch_version": ARCH_VERSION, "preprocess_version": PREPROCESS_VERSION, **tag}
    last = run / "last.pt"
    torch.manual_seed(config.seed)
    model = FusionModel(arch).to(device)
    # Built after the model, so that the model's initial weights do not depend on the hole loss.
    labels, head, base_xy = _hole_head(config, train_set, data_dir, tag, device, None if resume and last.exists() else model)
    optimizer = torch.optim.Adam([*model.parameters(), *(head.parameters() if head is not None else ())],
                                 lr=config.lr, weight_decay=config.weight_decay)
    history: list[dict] = []
    best, best_epoch, start_epoch = math.inf, -1, 0
    best_head = None  # the hole head of the best epoch (with the hole loss)
    if resume and last.exists():
        r = _resume_from(last, run, resolved, data_dir, head, config, device, scale, tag)
        model, optimizer, history, best, best_epoch = r["model"], r["optimizer"], r["history"], r["best"], r["best_epoch"]
        best_head, stats, rng_state = r["best_head"], r["stats"], r["rng_state"]
        start_epoch = len(history)
    else:
        rng_state, stats = None, _initial_pose_stats(train_set, labels)
    (run / "config.json").write_text(json.dumps(resolved, indent=2) + "\n")

    gen, train_loader, test_loader = _loaders(train_set, test_set, config, rng_state)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run / "tb"))
    if not history:  # epoch 0 = the untrained network, so the curves show the drop
        history.append({"epoch": 0, **{split: evaluate(model, loader, device, stats, scale, config.weights, head,
                                                       config.hole_weight, base_xy, config.hole_target)
                                       for split, loader in (("train", train_loader), ("test", test_loader))},
                        "seconds": 0.0})
        start_epoch = 1
    stale, best_state = ((len(history) - 1 - best_epoch) if best_epoch >= 0 else 0), None
    keys = LOSS_KEYS + ((HOLE_LOSS_KEY,) if head is not None else ())
    for epoch in range(max(start_epoch, 1), config.epochs + 1):
        if best_epoch >= 0 and stale >= config.patience:
            break
        t0 = time.perf_counter()
        train_losses, n = _train_epoch(model, train_loader, device, stats, scale, config, head, optimizer, keys, epoch,
                                       progress, base_xy)
        test_losses = evaluate(model, test_loader, device, stats, scale, config.weights, head, config.hole_weight,
                               base_xy, config.hole_target)
        seconds = time.perf_counter() - t0
        history.append({"epoch": epoch, "train": train_losses, "test": test_losses, "seconds": seconds,
                        "train_samples_per_s": n / seconds})
        _log_epoch(writer, epoch, config, train_losses, test_losses, head is not None, n, seconds, progress)
        if test_losses["total"] < best:
            best, best_epoch, stale = test_losses["total"], epoch, 0
            best_state, best_head = _cpu_state(model), _cpu_state(head)
            save_checkpoint(run / "fusion.pt", model, stats, scale,
                            {"epoch": epoch, "test_losses": test_losses, **_head_extra(best_head, config.hole_target),
                             **tag})
        else:
            stale += 1
            best_state = best_state if best_state is not None else _read_best(run)
        heads = {"hole_head": _cpu_state(head), "best_hole_head": best_head} if head is not None else {}
        save_checkpoint(last, model, stats, scale, {"optimizer": optimizer.state_dict(), "history": history, "best": best,
                                                     "best_epoch": best_epoch, "resolved": resolved, "best_model": best_state,
                                                     "shuffle_rng": gen.get_state(), **heads, **tag})
    writer.close()
    if best_epoch < 0:
        raise ValueError("no epoch was trained (epochs already reached?)")
    return _finish(run, train_set, test_set, history, best_epoch, device, tag, best_head, config)


def _hole_head(config: TrainConfig, train_set, data_dir, tag: dict, device, fresh: FusionModel | None):
    """``(labels, head, base_xy)``: the training split's labels (read once: the head's and the pose stats'), the hole
    head and the robot base's x, y for aim-point labels (``None`` each where unused); with ``config.init_from``, a
    ``fresh`` (not resumed) model and the head are warm-started from it."""
    labels = train_set.labels() if config.hole_weight > 0 else None
    aim_xy = robot_base_xy(tag) if labels is not None and config.hole_target == "aim" else None
    base_xy = None if aim_xy is None else torch.as_tensor(aim_xy, dtype=torch.float32, device=device)
    head = hole_head_for(labels, data_dir, aim_xy, config.hole_target).to(device) if labels is not None else None
    if config.init_from is not None and fresh is not None:
        _warm_start(config.init_from, fresh, head, fresh.arch)
    return labels, head, base_xy


def _warm_start(path: str, model: FusionModel, head: HoleHead | None, arch: ArchConfig) -> None:
    """``TrainConfig.init_from``: ``path``'s model weights (and hole head, where it has the same outputs) into
    ``model`` and ``head``; a checkpoint of another architecture is refused."""
    ckpt = read_checkpoint(path)
    if {"use_pose": True, "use_skips": True, **ckpt["arch"]} != arch.to_dict():
        raise ValueError(f"init_from={path!r} has architecture {ckpt['arch']}, not this run's {arch.to_dict()}")
    model.load_state_dict(ckpt["model"])
    state = ckpt.get("hole_head")
    if head is not None and state is not None and state["linear.weight"].shape == head.linear.weight.shape:
        head.linear.load_state_dict({"weight": state["linear.weight"], "bias": state["linear.bias"]})


def _cpu_state(module: torch.nn.Module | None) -> dict | None:
    """A CPU copy of ``module``'s state dict (``None`` for no module)."""
    return None if module is None else {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}


def _head_extra(state: dict | None, hole_target: str = "hole") -> dict:
    """``fusion.pt``'s ``hole_head`` entry (the auxiliary head of that epoch; served by FrozenEncoder.hole_xy) and,
    for a ``"relative"`` head, its ``hole_target`` (the server adds the tip; the other heads answer in the world)."""
    if state is None:
        return {}
    return {"hole_head": state, **({"hole_target": hole_target} if hole_target == "relative" else {})}


def _read_best(run: Path) -> dict:
    return read_checkpoint(run / "fusion.pt")["model"]


def _finish(run: Path, train_set, test_set, history, best_epoch, device, tag: dict, best_head: dict | None = None,
            config: TrainConfig | None = None) -> dict:
    encoder = load_encoder(run / "fusion.pt", device=str(device.type))
    tr_x, tr_y = codes_and_labels(encoder, train_set)
    te_x, te_y = codes_and_labels(encoder, test_set)
    fitted, aim, tip = {}, None, None
    hole_target = config.hole_target if config is not None else "hole"
    if best_head is not None:
        base_xy = robot_base_xy(tag)
        aim = aim_labels(te_y["hole_pose"], te_y["pose"], te_y["target_offset"], base_xy)
        tip = nominal_tip_xy(te_y["pose"], base_xy) if hole_target == "relative" else None
    if best_head is not None and config is not None and config.hole_fit == "ridge":
        sgd = head_probe(best_head, te_x, te_y["hole_pose"], te_y["shape"], tip_xy=tip)["hole_head_rmse_mm"]
        best_head = _ridge_head(run / "fusion.pt", run / "fusion.pt", best_head, tr_x, tr_y, tag, hole_target)
        fitted = {"hole_fit": "ridge", "hole_head_sgd_rmse_mm": sgd}
    best = next(h for h in history if h["epoch"] == best_epoch)
    metrics = {
        **tag,
        "best_epoch": best_epoch,
        "test": best["test"],
        "history": history,
        "probe": {**linear_probes(tr_x, tr_y, te_x, te_y),
                  **_head_probe(best_head, te_x, te_y["hole_pose"], te_y["shape"], aim, tip_xy=tip),
                  **({"hole_target": hole_target} if best_head is not None and hole_target != "hole" else {}),
                  **fitted},
        "paper_test": {"total": 1.5e-3, "rgb": 8.7e-4, "depth": 6.3e-4, "pose": 1.05e-5},
        "train_samples_per_s": float(np.median([h["train_samples_per_s"] for h in history if "train_samples_per_s" in h])),
    }
    (run / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_curves(history, run / "loss_curves.png")
    plot_predictions(run / "fusion.pt", test_set, run / "predictions.png", device)
    return metrics


def _ridge_head(source: Path, out: Path, head: dict, codes, labels: dict, tag: dict, hole_target: str,
                alpha: float = HOLE_RIDGE_ALPHA) -> dict:
    """``source``'s checkpoint with its hole head replaced by :func:`ridge_head_state` of ``codes`` and ``labels``
    (a split's :func:`codes_and_labels`; the aim point with ``hole_target="aim"``), written atomically to ``out``;
    returns the new head's state."""
    targets = head_labels(hole_target, labels["hole_pose"], labels["pose"], labels["target_offset"],
                          robot_base_xy(tag) if hole_target == "aim" else None)
    new = ridge_head_state(head, codes, targets, yaw_defined(labels["shape"]), alpha)
    ckpt = read_checkpoint(source)
    tmp = Path(out).with_suffix(".tmp")
    torch.save({**ckpt, "hole_head": new, "hole_fit": "ridge"}, tmp)
    tmp.replace(out)
    return new


def refit_hole_head(checkpoint: str | Path, data_dir: str | Path, out: str | Path, hole_target: str = "hole",
                    alpha: float = HOLE_RIDGE_ALPHA) -> dict:
    """``TrainConfig.hole_fit="ridge"`` for an encoder already trained: ``checkpoint``'s hole head refitted on the
    frozen code of ``data_dir``'s training split (a dataset of the encoder's condition; its own, for the numbers
    of its ``metrics.json``), written to ``out`` (a new file: ``checkpoint`` is kept). ``hole_target``: what its
    head learned (``"aim"`` for ``--hole-target aim``; a ``"relative"`` head says so in its checkpoint). Returns the test split's ``hole_head_rmse_mm`` (refitted),
    ``hole_head_sgd_rmse_mm`` (the source's head) and the same on the training split (``train_*``)."""
    if Path(out).resolve() == Path(checkpoint).resolve():
        raise ValueError(f"out={str(out)!r} is the source checkpoint; give a new path (the source is kept)")
    if hole_target not in HOLE_TARGETS:
        raise ValueError(f"hole_target={hole_target!r}; valid targets are {list(HOLE_TARGETS)}")
    ckpt = read_checkpoint(checkpoint)
    saved = ckpt.get("hole_target", "hole")
    if saved == "relative" and hole_target not in ("hole", "relative"):
        raise ValueError(f"hole_target={hole_target!r}, but {checkpoint}'s head learned the hole relative to the peg "
                         "(hole_target 'relative')")
    if hole_target == "relative" and saved != "relative":
        raise ValueError(f"hole_target='relative', but {checkpoint}'s head learned the hole in the world; give the "
                         "target it was trained with ('hole' or 'aim')")
    hole_target = "relative" if saved == "relative" else hole_target
    encoder = load_encoder(checkpoint, device="cpu")
    encoder.require_hole_head(f"the fusion encoder {checkpoint}", "a hole head refit")
    condition, kwargs = checkpoint_condition(ckpt)
    train_set, test_set, tag = _open_dataset(data_dir, condition, kwargs)
    (tr_x, tr_y), (te_x, te_y) = codes_and_labels(encoder, train_set), codes_and_labels(encoder, test_set)
    new = _ridge_head(Path(checkpoint), Path(out), ckpt["hole_head"], tr_x, tr_y, tag, hole_target, alpha)
    base_xy = robot_base_xy(tag) if hole_target == "relative" else None

    def err(state, x, y):
        tip = None if base_xy is None else nominal_tip_xy(y["pose"], base_xy)
        return head_probe(state, x, y["hole_pose"], y["shape"], tip_xy=tip)["hole_head_rmse_mm"]

    return {"hole_head_rmse_mm": err(new, te_x, te_y), "hole_head_sgd_rmse_mm": err(ckpt["hole_head"], te_x, te_y),
            "train_hole_head_rmse_mm": err(new, tr_x, tr_y),
            "train_hole_head_sgd_rmse_mm": err(ckpt["hole_head"], tr_x, tr_y), "alpha": alpha, "out": str(out)}
