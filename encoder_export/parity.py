"""Rollout comparisons over long tactile streams: ONNX fp32 vs torch, quantized ONNX vs float, integer kernel
vs float, and quantized ONNX vs the integer kernel in LSB.

Metrics: relative state error ||s_q - s_f|| / ||s_f|| and cosine of the concatenated SSM
states of all layers after the last tick; the fp32 check takes the max over ticks and state tensors.
The quantized ONNX (`step_int8.onnx`, onnx_integer.py) carries the firmware's integer states; they are
dequantized with the image's scales for the comparison with the float step.
"""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import torch

from integer_step import IntegerStep, quantize_input
from tacbase.progress import progress as progress_bar
from tacmamba.encoder import TacMambaEncoder

from .errors import ExportError


def ort_session(model_path_or_bytes, threads: int = 1) -> ort.InferenceSession:
    """An onnxruntime CPU session of a model file or its bytes, `threads` intra/inter-op threads."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = threads
    so.log_severity_level = 3
    src = str(model_path_or_bytes) if not isinstance(model_path_or_bytes, bytes) else model_path_or_bytes
    return ort.InferenceSession(src, so, providers=["CPUExecutionProvider"])


def _rel(a, b) -> float:
    nb = float(np.linalg.norm(b))
    na = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
    return na / nb if nb > 0 else na


def _cos(a, b) -> float:
    a, b = np.ravel(a).astype(np.float64), np.ravel(b).astype(np.float64)
    den = np.linalg.norm(a) * np.linalg.norm(b)
    return float(a @ b / den) if den > 0 else 1.0


@torch.no_grad()
def torch_rollout(encoder: TacMambaEncoder, x: np.ndarray, progress: bool = False):
    """x (L, C) force [N] -> (features (L, C*D), per-tick list of state tensor lists as numpy)."""
    st = encoder.init_state(1)
    feats, states = [], []
    for t in progress_bar(range(x.shape[0]), desc="torch step", quiet=not progress, leave=False, mininterval=2.0):
        f, st = encoder.step(torch.from_numpy(x[t:t + 1]), st)
        feats.append(f.numpy()[0])
        states.append([s.numpy().copy() for s in st.tensors()])
    return np.stack(feats), states


_ORT_DTYPES = {"tensor(float)": np.float32, "tensor(double)": np.float64, "tensor(int64)": np.int64,
               "tensor(int32)": np.int32, "tensor(int16)": np.int16}


def zero_states(sess: ort.InferenceSession) -> list[np.ndarray]:
    """The initial (all-zero) state tensors of a step model, in its input order after `x`, in the model's own
    shapes and dtypes (float for step_fp32.onnx, the firmware's integers for step_int8.onnx)."""
    out = []
    for i in sess.get_inputs()[1:]:
        if i.type not in _ORT_DTYPES or not all(isinstance(d, int) for d in i.shape):
            raise ExportError(f"state input {i.name!r}: unsupported type {i.type} or symbolic shape {i.shape}")
        out.append(np.zeros(i.shape, _ORT_DTYPES[i.type]))
    return out
def ort_step_seconds(path, x: np.ndarray, threads: int = 1) -> list[float]:
    """Wall-clock seconds of each ``sess.run`` of a streaming step graph over `x` (ticks, channels), states fed
    back from the zero state: the per-tick latency the latency benchmarks report."""
    import time

    sess = ort_session(path, threads=threads)
    names = [i.name for i in sess.get_inputs()]
    st = zero_states(sess)
    ts = []
    for t in range(x.shape[0]):
        feed = dict(zip(names, [x[t:t + 1]] + st))
        t0 = time.perf_counter()
        out = sess.run(None, feed)
        ts.append(time.perf_counter() - t0)
        st = out[1:]
    return ts




def ort_rollout(sess: ort.InferenceSession, encoder: TacMambaEncoder | None, x: np.ndarray, progress: bool = False,
                desc: str = "onnxruntime"):
    """x (L, C) force [N] -> (features (L, C*D), per-tick list of the model's output state tensors). The
    encoder is not needed (the initial state is zeros of the model's input types); kept for callers."""
    names = [i.name for i in sess.get_inputs()]
    st = zero_states(sess)
    feats, states = [], []
    for t in progress_bar(range(x.shape[0]), desc=desc, quiet=not progress, leave=False, mininterval=2.0):
        out = sess.run(None, dict(zip(names, [x[t:t + 1]] + st)))
        feats.append(out[0][0])
        st = out[1:]
        states.append(st)
    return np.stack(feats), states


def fp32_parity(sess, encoder, x, progress=False) -> dict:
    """Max over ticks and state tensors of the relative state error, ONNX fp32 vs torch step."""
    f_t, s_t = torch_rollout(encoder, x, progress)
    f_o, s_o = ort_rollout(sess, encoder, x, progress, "onnx fp32")
    per_tick = np.array([[_rel(a, b) for a, b in zip(so, st)] for so, st in zip(s_o, s_t)])
    return {"max_rel_state_err": float(per_tick.max()),
            "max_rel_state_err_per_tensor": [float(v) for v in per_tick.max(axis=0)],
            "max_rel_feature_err": float(max(_rel(a, b) for a, b in zip(f_o, f_t))),
            "ticks": int(x.shape[0])}, (f_t, s_t)


def _ssm_concat(states, n_layers):
    return np.concatenate([np.ravel(states[2 + 2 * i]) for i in range(n_layers)])


def quantized_metrics(f_q, s_q_last, f_f, s_f_last, n_layers: int) -> dict:
    """Compare a quantized rollout's final state and features to the float rollout."""
    hq, hf = _ssm_concat(s_q_last, n_layers), _ssm_concat(s_f_last, n_layers)
    per_layer = [_rel(s_q_last[2 + 2 * i], s_f_last[2 + 2 * i]) for i in range(n_layers)]
    conv = [_rel(s_q_last[1 + 2 * i], s_f_last[1 + 2 * i]) for i in range(n_layers)]
    feat_rel = np.array([_rel(a, b) for a, b in zip(f_q, f_f)])
    return {"state_rel_err": _rel(hq, hf), "state_cosine": _cos(hq, hf),
            "ssm_rel_err_per_layer": per_layer, "conv_rel_err_per_layer": conv,
            "feature_rel_err_median": float(np.median(feat_rel)), "feature_rel_err_max": float(feat_rel.max()),
            "feature_cosine_min": float(min(_cos(a, b) for a, b in zip(f_q, f_f)))}


def integer_states_as_float(kernel: IntegerStep, states) -> list:
    """The integer ONNX model's state tensors [revin, conv_0, ssm_0, ...] -> real values (revin as None)."""
    n = kernel.n_layers
    st = kernel.init_state(1)
    for i in range(n):
        st.conv[i] = np.asarray(states[1 + 2 * i])
        st.ssm[i] = np.asarray(states[2 + 2 * i])
    ds = kernel.dequantize_state(st)
    out = [None]
    for i in range(n):
        out += [ds[f"conv_state_{i}"], ds[f"ssm_state_{i}"]]
    return out


def int8_parity(sess, encoder, x, float_rollout, progress=False, kernel: IntegerStep | None = None) -> dict:
    """Quantized ONNX rollout vs float. With `kernel` (the image's IntegerStep) the model's states are the
    firmware's integers and are dequantized for the comparison; without it they are taken as real values."""
    f_f, s_f = float_rollout
    f_q, s_q = ort_rollout(sess, encoder, x, progress, "onnx int8")
    if kernel is not None:
        s_q = [integer_states_as_float(kernel, s) for s in s_q]
    n = encoder.config.n_layers
    out = quantized_metrics(f_q, s_q[-1], f_f, s_f[-1], n)
    traj = [_rel(_ssm_concat(a, n), _ssm_concat(b, n)) for a, b in zip(s_q, s_f)]
    out["state_rel_err_max_over_ticks"] = float(max(traj))
    out["ticks"] = int(x.shape[0])
    out["_trajectory"] = traj
    return out, f_q


def integer_parity(kernel: IntegerStep, encoder, x, float_rollout, f_int8=None, progress=False) -> dict:
    """The numpy integer kernel (the firmware reference) vs float, and vs the int8 ONNX features."""
    f_f, s_f = float_rollout
    xq = quantize_input(x)
    st = kernel.init_state(1)
    feats, traj = [], []
    sat = 0
    n = encoder.config.n_layers
    fine = 2.0 ** -16 if kernel.state_bits == 32 else 1.0
    scales = [np.asarray(kernel.image[f"L{i}.ssm.scale"], np.float64)[None] * fine for i in range(n)]
    limit = 2 ** (kernel.state_bits - 1) - 1
    for t in progress_bar(range(x.shape[0]), desc="integer kernel", quiet=not progress, leave=False, mininterval=2.0):
        fq, st = kernel.step(xq[t:t + 1], st)
        feats.append(fq[0])
        sat += sum(int(np.count_nonzero(np.abs(s.astype(np.int64)) >= limit)) for s in st.ssm)
        hq = np.concatenate([np.ravel(st.ssm[i] * scales[i]) for i in range(n)])
        traj.append(_rel(hq, _ssm_concat(s_f[t], n)))
    feats_q = np.stack(feats)
    ds = kernel.dequantize_state(st)
    s_last = [None] * (1 + 2 * n)
    for i in range(n):
        s_last[1 + 2 * i] = ds[f"conv_state_{i}"]
        s_last[2 + 2 * i] = ds[f"ssm_state_{i}"]
    out = quantized_metrics(feats_q * kernel.feat_scale, s_last, f_f, s_f[-1], n)
    out["saturated_state_element_ticks"] = sat
    out["state_rel_err_max_over_ticks"] = float(max(traj))
    out["_trajectory"] = traj
    if f_int8 is not None:
        lsb = np.abs(feats_q.astype(np.int64) - np.round(np.asarray(f_int8) / kernel.feat_scale).astype(np.int64))
        out["feature_lsb_diff_vs_int8_onnx"] = {"max": int(lsb.max()), "mean": float(lsb.mean()),
                                                "frac_within_1": float(np.mean(lsb <= 1))}
    return out


def lsb_distribution(v: np.ndarray) -> dict:
    """max / median / mean of |difference| in LSB, and the fractions exactly equal and within 1 LSB."""
    v = np.asarray(v)
    return {"max": int(v.max()), "median": float(np.median(v)), "mean": float(v.mean()),
            "frac_exact": float(np.mean(v == 0)), "frac_within_1": float(np.mean(v <= 1))}


def integer_step_fn(kernel: IntegerStep):
    """Adapter for onnx_vs_kernel_lsb: a stateful x_q (C,) -> (feature int16 (C*D,), states in ONNX input
    order) around the batched IntegerStep (batch 1)."""
    box = [kernel.init_state(1)]

    def step(xq_t):
        f, st = kernel.step(np.asarray(xq_t)[None], box[0])
        box[0] = st
        return f[0], [st.revin[None]] + [a for i in range(kernel.n_layers) for a in (st.conv[i], st.ssm[i])]

    return step


def onnx_vs_kernel_lsb(sess, step, x: np.ndarray, feat_scale: float, progress: bool = False) -> dict:
    """Free-running rollouts of the integer ONNX model and an integer kernel on the same force stream x (L, C):
    |difference| in LSB of the int16 feature (recovered from the DequantizeLinear output as
    round(feature / feat_scale)) and of every state integer, per tick. `step(x_q12 (C,))` advances the kernel
    and returns (feature ints, state arrays in the model's input order), e.g. integer_step_fn(IntegerStep).
    Both run from zero state and feed back their own states, so one differing bit anywhere would propagate."""
    names = [i.name for i in sess.get_inputs()]
    st_o = zero_states(sess)
    xq = quantize_input(x)
    xf = np.asarray(x, np.float32)
    feat, state = [], []
    first = None
    for t in progress_bar(range(x.shape[0]), desc="onnx vs integer kernel", quiet=not progress, leave=False,
                  mininterval=2.0):
        out = sess.run(None, dict(zip(names, [xf[t:t + 1]] + st_o)))
        st_o = out[1:]
        f_k, ref = step(xq[t])
        f_o = np.round(out[0][0].astype(np.float64) / feat_scale).astype(np.int64)
        df = np.abs(f_o - np.asarray(f_k, np.int64)).ravel()
        ds = np.concatenate([np.abs(np.asarray(a, np.int64) - np.asarray(b, np.int64)).ravel()
                             for a, b in zip(st_o, ref)])
        if first is None and (df.any() or ds.any()):
            first = t
        feat.append(df)
        state.append(ds)
    return {"ticks": int(x.shape[0]), "feature_lsb": lsb_distribution(np.concatenate(feat)),
            "state_lsb": lsb_distribution(np.concatenate(state)), "first_mismatch_tick": first,
            "method": "free-running from zero state, same input (the graph quantizes the float32 force with the "
                      "host rule); feature LSB = round(feature / feat scale); states compared as integers"}
