"""Readout accuracy of float vs quantized features: the accuracy drop the quantization costs.

Protocol (the count evaluation of `tacmamba eval`): held-out episodes of the checkpoint's task from
tactile_data's generator (for the button, the press process the checkpoint was trained on), L = 5000 ticks; at
every 25th tick from tick 100 a readout predicts label_count (events so far, clipped to the readout's classes)
from the encoder feature, and accuracy is the fraction of correct queries. The readout is the checkpoint's
trained `tacmamba.readout.Readout` (module "readout", as `python -m tacmamba train` saves it) when present;
otherwise a ridge-regularised linear one-vs-rest classifier fitted in closed form on float features of training
episodes. The same readout is applied unchanged to the float features and to the quantized ones (int8 integer
ONNX, integer kernel); drop = 100 * (acc_float - acc_quantized) points.
"""

from __future__ import annotations

import numpy as np
import torch

from tacbase.progress import progress as progress_bar
from tactile_data import TASKS, GeneratorConfig, generate_batch

from .calibration import trained_presses
from .parity import ort_rollout

MAX_COUNT = 8
QUERY_EVERY = 25
QUERY_START = 100


def _queries(length: int) -> np.ndarray:
    return np.arange(QUERY_START, length, QUERY_EVERY)


def _design(feats: np.ndarray, mean=None, std=None):
    if mean is None:
        mean, std = feats.mean(0), feats.std(0) + 1e-6
    z = (feats - mean) / std
    return np.concatenate([z, np.ones((z.shape[0], 1))], axis=1), mean, std


def fit_readout(feats: np.ndarray, labels: np.ndarray, ridge: float = 1e-2):
    """feats (n, F), labels (n,) ints in [0, MAX_COUNT] -> readout parameters."""
    X, mean, std = _design(feats)
    Y = np.eye(MAX_COUNT + 1)[labels]
    W = np.linalg.solve(X.T @ X + ridge * X.shape[0] * np.eye(X.shape[1]), X.T @ Y)
    return W, mean, std


def predict(readout, feats: np.ndarray) -> np.ndarray:
    """feats (n, feature_dim) -> predicted class (n,) int of the fitted linear readout (W, mean, std)."""
    W, mean, std = readout
    X, _, _ = _design(feats, mean, std)
    return np.argmax(X @ W, axis=1)


def trained_readout(encoder, extra: dict):
    """The checkpoint's trained readout as a predict function (features (n, F) -> counts), or None."""
    sd = (extra or {}).get("state_dicts", {}).get("readout")
    if sd is None or "n_count" not in extra:
        return None
    from tacmamba.readout import Readout

    head = Readout(encoder.feature_dim, int(extra["n_count"]))
    try:
        head.load_state_dict(sd)
    except RuntimeError:
        return None
    head.eval()

    def fn(feats):
        with torch.no_grad():
            return head(torch.as_tensor(feats, dtype=torch.float32))[0].argmax(-1).numpy()
    return fn, int(extra["n_count"])


@torch.no_grad()
def accuracy_drop(encoder, int8_session, kernel, extra: dict, n_train: int = 8, n_test: int = 4,
                  length: int = 5000, seed: int = 0, progress: bool = False) -> dict:
    """Readout accuracy (fraction of correct count queries) on float features, the int8 ONNX session's and the
    integer kernel's, over n_test held-out episodes of `length` 100 Hz ticks; drops in percentage points
    (module docstring for the protocol)."""
    extra = extra if isinstance(extra, dict) else {}
    task = extra.get("train_config", {}).get("task") or extra.get("task") or "button"
    task = task if task in TASKS else "button"
    trained = trained_readout(encoder, extra)
    max_count = trained[1] - 1 if trained else MAX_COUNT
    # the press process the checkpoint's readout was trained on; a fitted readout can use the training default
    presses = trained_presses(extra) if trained else "diverse"
    gcfg = GeneratorConfig(task=task, length_ticks=length, button_presses=presses)
    ch = encoder.config.n_channels
    q = _queries(length)

    def episodes(n, s):
        x, lab = generate_batch(gcfg, n * ch, s)
        # channels = independent episodes of the same task; the label is channel 0's
        x = x[:, :, 0].reshape(n, ch, length).transpose(0, 2, 1).astype(np.float32)
        return x, np.clip(lab["label_count"].reshape(n, ch, length)[:, 0], 0, max_count)

    if trained:
        predict_fn, kind = trained[0], "trained readout from the checkpoint (tacmamba.readout.Readout)"
    else:
        xtr, ytr = episodes(n_train, 7000 + seed)
        ftr = encoder(torch.from_numpy(xtr)).numpy()[:, q].reshape(-1, encoder.feature_dim)
        readout = fit_readout(ftr, ytr[:, q].reshape(-1))
        predict_fn, kind = (lambda f: predict(readout, f)), "ridge one-vs-rest readout fitted on float features"
    xte, yte = episodes(n_test, 8000 + seed)
    y = yte[:, q].reshape(-1)
    f_float = encoder(torch.from_numpy(xte)).numpy()[:, q].reshape(-1, encoder.feature_dim)
    f_int8 = np.concatenate([ort_rollout(int8_session, encoder, xte[i], False)[0][q]
                             for i in progress_bar(range(n_test), desc="int8 ONNX episodes", quiet=not progress)])
    f_kernel = kernel.rollout(xte)[0][:, q].reshape(-1, encoder.feature_dim)
    acc = {name: float(np.mean(predict_fn(f) == y)) for name, f in
           (("float", f_float), ("int8_onnx", f_int8), ("integer_kernel", f_kernel))}
    return {"task": task, "button_presses": gcfg.button_presses, "readout": kind,
            "protocol": f"label_count at every {QUERY_EVERY}th tick from tick "
            f"{QUERY_START}, L={length}", "train_episodes": 0 if trained else n_train, "test_episodes": n_test,
            "queries": int(y.size), "accuracy_float": acc["float"], "accuracy_int8_onnx": acc["int8_onnx"],
            "accuracy_integer_kernel": acc["integer_kernel"],
            "accuracy_drop_points": 100.0 * (acc["float"] - acc["int8_onnx"]),
            "accuracy_drop_points_integer_kernel": 100.0 * (acc["float"] - acc["integer_kernel"])}
