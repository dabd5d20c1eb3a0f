"""Linear probes of the frozen fusion code (``metrics.json``'s ``probe``): ridge regressions on the test split.

What the 128-d code carries, measured without training anything but a ridge model on top: the tip's offset from the
hole target, contact, and (where the hole moves) its position and yaw. :mod:`robosuite_peg.fusion.train` runs them
after training and re-exports these names.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from robosuite_peg.fusion.model import HoleHead

HOLE_STATIC_STD_M = 1e-6
"""Below this std (m) of the hole's x or y in a split, the hole does not move there: no hole probe."""
HOLE_STATIC_YAW_STD_RAD = 1e-4
"""Below this std (rad) of the hole's yaw in a split, the hole does not turn there: no yaw estimate or probe."""
HOLE_RIDGE_ALPHA = 10.0
"""Ridge penalty of the refitted hole head (``TrainConfig.hole_fit="ridge"``), on standardised codes. On the
``reliable-uncertain`` preset's dataset (9 633 training samples) 0.01 to 10 give the same test error within
0.01 mm (0.81 mm), 1000 loses 0.03 mm: the penalty only guards a small training split."""


def yaw_defined(shape_index):
    """Per sample: whether its hole has a yaw (a shape with a finite symmetry; the circle fits at any yaw). Takes
    the dataset's ``shape`` (index into ``SHAPES``), a tensor or an array; returns the same kind, bool."""
    from robosuite_peg.models.shapes import SHAPES, symmetry_angle

    has_yaw = [symmetry_angle(s) > 0.0 for s in SHAPES]
    if isinstance(shape_index, torch.Tensor):
        return torch.as_tensor(has_yaw, device=shape_index.device)[shape_index.long()]
    return np.asarray(has_yaw)[np.asarray(shape_index, dtype=int)]


def ridge_fit(x: np.ndarray, y: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ridge regression on standardised inputs: returns (mean, std, weights, bias)."""
    mean, std = x.mean(0), x.std(0) + 1e-8
    z = (x - mean) / std
    y_mean = y.mean(0)
    w = np.linalg.solve(z.T @ z + alpha * np.eye(z.shape[1]), z.T @ (y - y_mean))
    return mean, std, w, y_mean


def ridge_predict(model, x: np.ndarray) -> np.ndarray:
    mean, std, w, b = model
    return ((x - mean) / std) @ w + b


def _r2(y: np.ndarray, pred: np.ndarray) -> tuple[float, list[float]]:
    """Pooled R^2 over the columns and R^2 per column."""
    ss_res = ((y - pred) ** 2).sum(0)
    ss_tot = ((y - y.mean(0)) ** 2).sum(0) + 1e-12
    return float(1 - ss_res.sum() / ss_tot.sum()), (1 - ss_res / ss_tot).tolist()


def hole_probe(train_x, train_hole, test_x, test_hole, alpha: float = 1.0) -> dict:
    """Ridge probe of the hole's world (x, y) (``hole_pose[:, :2]``, m) from the frozen code, on the test split.

    Returns ``hole_xy_r2`` (pooled over x and y), ``hole_xy_r2_xy``, ``hole_xy_rmse_mm`` (of the 2-D error)
    and ``hole_xy_std_mm`` (the test split's spread per axis). Where the hole does not move (std below
    :data:`HOLE_STATIC_STD_M` on either axis of either split: the paper condition) R^2 is undefined and
    every value is ``None``, with ``hole_xy_note`` saying why.
    """
    tr, te = np.asarray(train_hole, dtype=float)[:, :2], np.asarray(test_hole, dtype=float)[:, :2]
    std = {"train": tr.std(0) if len(tr) else np.zeros(2), "test": te.std(0) if len(te) else np.zeros(2)}
    out = {"hole_xy_std_mm": (1000 * std["test"]).round(4).tolist()}
    static = [split for split, s in std.items() if np.any(s < HOLE_STATIC_STD_M)]
    if static:
        return {**out, "hole_xy_r2": None, "hole_xy_r2_xy": None, "hole_xy_rmse_mm": None,
                "hole_xy_note": f"the hole does not move in the {' and '.join(static)} split (std of x, y "
                                f"{(1000 * std[static[0]]).round(4).tolist()} mm): no position to probe"}
    pred = ridge_predict(ridge_fit(train_x, tr, alpha), test_x)
    r2, r2_axes = _r2(te, pred)
    out.update({"hole_xy_r2": r2, "hole_xy_r2_xy": r2_axes,
                "hole_xy_rmse_mm": float(1000 * np.sqrt(((te - pred) ** 2).sum(1).mean())), "hole_xy_note": None})
    return out


def yaw_probe(train_x, train_hole, test_x, test_hole, alpha: float = 1.0, train_shape=None, test_shape=None) -> dict:
    """Ridge probe of the hole's yaw (``hole_pose[:, 2]``, rad) from the frozen code, on the test split:
    ``hole_yaw_rmse_deg`` and ``hole_yaw_std_deg`` (the test split's spread), ``None`` where the hole does not
    turn (yaw std below :data:`HOLE_STATIC_YAW_STD_RAD` in either split). With the samples' shapes, only the
    holes that have a yaw count (:func:`yaw_defined`: not the circle's)."""
    tr = np.asarray(train_hole, dtype=float).reshape(-1, 3)[:, 2:]
    te = np.asarray(test_hole, dtype=float).reshape(-1, 3)[:, 2:]
    if train_shape is not None:
        keep = yaw_defined(train_shape)
        train_x, tr = np.asarray(train_x)[keep], tr[keep]
    if test_shape is not None:
        keep = yaw_defined(test_shape)
        test_x, te = np.asarray(test_x)[keep], te[keep]
    std = float(te.std()) if len(te) else 0.0
    if (float(tr.std()) if len(tr) else 0.0) < HOLE_STATIC_YAW_STD_RAD or std < HOLE_STATIC_YAW_STD_RAD:
        return {"hole_yaw_rmse_deg": None, "hole_yaw_std_deg": math.degrees(std)}
    pred = ridge_predict(ridge_fit(train_x, tr, alpha), test_x)
    return {"hole_yaw_rmse_deg": math.degrees(float(np.sqrt(((te - pred) ** 2).mean()))),
            "hole_yaw_std_deg": math.degrees(std)}


def ridge_head_state(state: dict, codes, targets, yaw_mask=None, alpha: float = HOLE_RIDGE_ALPHA) -> dict:
    """A :class:`HoleHead` state dict (``state``'s ``mean`` and ``std`` buffers kept) whose linear layer is the
    closed-form ridge regression of ``targets`` ((N, 3): world x, y (m) and yaw (rad), as ``hole_pose``) on the frozen
    ``codes`` (N, 128): the least-squares head of that code, which the head trained jointly with the encoder (by
    Adam, as the code moved) does not reach. A yaw head's yaw column is fitted on the ``yaw_mask`` samples only
    (:func:`yaw_defined`; default all)."""
    mean, std = state["mean"].double().numpy(), state["std"].double().numpy()
    n = mean.size
    codes, targets = np.asarray(codes, dtype=float), np.asarray(targets, dtype=float).reshape(-1, 3)
    weight, bias = np.zeros((n, codes.shape[1])), np.zeros(n)
    every = np.ones(len(codes), dtype=bool)
    fits = [(slice(0, 2), every)]  # x, y on every sample; a yaw head's yaw on the samples that have one
    if n == 3:
        fits.append((slice(2, 3), every if yaw_mask is None else np.asarray(yaw_mask, dtype=bool)))
    for cols, keep in fits:
        m, s, w, b = ridge_fit(codes[keep], targets[keep][:, cols], alpha)
        # ridge: ((x - m) / s) @ w + b (m); the head: (W x + c) * std + mean, so W = (w / s).T / std.
        weight[cols] = ((w / s[:, None]) / std[None, cols]).T
        bias[cols] = (b - (m / s) @ w - mean[cols]) / std[cols]
    out = {k: v.clone() for k, v in state.items()}
    out["linear.weight"] = torch.as_tensor(weight, dtype=torch.float32)
    out["linear.bias"] = torch.as_tensor(bias, dtype=torch.float32)
    return out


def head_probe(state: dict | None, codes: np.ndarray, hole_pose: np.ndarray, shape=None, aim=None,
               tip_xy=None) -> dict:
    """With the hole loss (``state``: the best epoch's head, as in ``fusion.pt``): ``hole_head_rmse_mm``, the
    Euclidean error of the head's (x, y) on the test split against the hole, with ``aim`` (the split's
    :func:`~robosuite_peg.fusion.train.aim_labels`) ``aim_rmse_mm`` against the aim point (the error of the true tip offset the
    ``fusion_hole`` state reads, whatever the head learned), and ``hole_head_yaw_rmse_deg`` (``None`` without a
    yaw head; over the holes that have a yaw, :func:`yaw_defined`). ``tip_xy`` (N, 2): each sample's nominal tip in
    the world, added to the head's (x, y): the served estimate of a ``"relative"`` head."""
    if state is None:
        return {}
    extra = {} if aim is None else {"aim_rmse_mm": head_probe(state, codes, aim, tip_xy=tip_xy)["hole_head_rmse_mm"]}
    head = HoleHead(state["mean"], state["std"])
    head.load_state_dict(state)
    with torch.no_grad():
        pred = head.predict_m(torch.as_tensor(codes, dtype=torch.float32)).double().numpy()
    if tip_xy is not None:
        pred[:, :2] += np.asarray(tip_xy, dtype=float)
    pose = np.asarray(hole_pose, dtype=float).reshape(-1, 3)
    err = pred[:, :2] - pose[:, :2]
    keep = np.ones(len(pose), dtype=bool) if shape is None else yaw_defined(shape)
    yaw = (math.degrees(float(np.sqrt(((pred[keep, 2] - pose[keep, 2]) ** 2).mean()))) if head.has_yaw and keep.any()
           else None)
    return {"hole_head_rmse_mm": float(1000 * np.sqrt((err ** 2).sum(1).mean())), "hole_head_yaw_rmse_deg": yaw, **extra}


def linear_probes(train_x, train_y, test_x, test_y, alpha: float = 1.0) -> dict:
    """Ridge probes from the frozen code: R^2 of the tip's offset from the hole target, accuracy of contact,
    and (when the labels hold ``hole_pose``) the hole position probe of :func:`hole_probe`."""
    off_model = ridge_fit(train_x, train_y["target_offset"], alpha)
    pred = ridge_predict(off_model, test_x)
    y = test_y["target_offset"]
    r2, r2_axes = _r2(y, pred)
    out = {"target_offset_r2": r2, "target_offset_r2_xyz": r2_axes,
           "target_offset_rmse_mm": float(1000 * np.sqrt(((y - pred) ** 2).sum(1).mean()))}
    c_train = train_y["contact"].astype(float) * 2 - 1
    c_test = test_y["contact"].astype(bool)
    majority = bool(c_train.mean() > 0)
    out["contact_majority_accuracy"] = float((c_test == majority).mean()) if c_test.size else float("nan")
    if np.unique(c_train).size > 1:
        c_model = ridge_fit(train_x, c_train[:, None], alpha)
        out["contact_accuracy"] = float(((ridge_predict(c_model, test_x)[:, 0] > 0) == c_test).mean())
    else:
        out["contact_accuracy"] = out["contact_majority_accuracy"]  # one class only in train: nothing to learn
    out["contact_fraction_test"] = float(c_test.mean()) if c_test.size else float("nan")
    if "hole_pose" in train_y and "hole_pose" in test_y:
        out.update(hole_probe(train_x, train_y["hole_pose"], test_x, test_y["hole_pose"], alpha))
        if out["hole_xy_r2"] is not None:
            out.update(yaw_probe(train_x, train_y["hole_pose"], test_x, test_y["hole_pose"], alpha,
                                 train_y.get("shape"), test_y.get("shape")))
    return out
