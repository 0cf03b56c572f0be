"""integer_step: the quantized TacMamba step as integers, below both the export stage and the firmware.

One family, as TFLite Micro keeps reference and optimized kernels side by side (numpy only; imports only
tacbase):

========================  ===================================================================================
`QUANTIZATION.md`         the spec: every width, scale, rounding and table of one tick
`fixed_point`, `lut`      the spec's primitives (rounding shifts, requantisation, division, isqrt, tables)
`tick_steps.TickStep`     the numbered steps of a tick, used by the kernels, the ONNX builders and the C
`image_format`            the firmware image `tacmamba.fwimg`: container, reading, writing
`image_layout`            the one validation of an image (header config vs sections), its sizes and scales
`limits`                  the model sizes the kernel holds (checked before anything is allocated)
`kernel`                  the one API: `IntegerState`, `quantize_input`, `StepKernel`, `Stream`
`reference.ReferenceStep` one row at a time, no float: the firmware's reference
`batched.IntegerStep`     vectorised over rows: long rollouts over many episodes
========================  ===================================================================================

Glossary (mamba-minimal style): the single-letter names of the code, the image and the spec, and the
symbols of the paper (Sec. III-A: Eq. 1, dh/dt = A h + B x, y = C h; Eq. 2, h_t = A-bar h_{t-1} + B-bar x_t)
and of Gu & Dao (Mamba, 2023, Sec. 3 and Algorithm 2).

====  =================  ===========================================================================
name  config word        meaning (paper / Gu & Dao symbol)
====  =================  ===========================================================================
D     d_model            width of the residual stream h and of the feature per channel (D)
E     d_inner            inner width of a Mamba block, expand * D (Gu & Dao write ED: their E is `expand`)
N     d_state            SSM state size per inner channel (N: h(t) in R^N in the paper and Gu & Dao)
K     d_conv             kernel length of the causal depthwise conv (Gu & Dao: the conv1d of width 4)
R     dt_rank            rank of the Delta projection, ceil(D / 16) (Gu & Dao: dt_rank)
C     n_channels         force channels of the fingertip; each runs the network independently
L     (stream length)    ticks of a rollout (Gu & Dao: sequence length L); layers are `n_layers`
A     L{l}.A.q           state matrix, diagonal and negative: A = -exp(A_log) (A); stored |A| / ln 2
B, C  x_proj output      input and output projections of the selective SSM, functions of x_t (B_t, C_t)
Delta softplus output    step size, softplus(dt_proj(dr)) (Delta_t); dr is x_proj's first R outputs
dA    decay              exp(Delta A) per (e, n) (A-bar = exp(Delta t A) of Eq. 2, zero-order hold)
dx    Delta * x          the input term before B (B-bar x_t ~ Delta_t B_t x_t, Gu & Dao's simplified B-bar)
h     ssm_state          SSM state (rows, E, N) (h_t); `h` in the kernels' residual code is the residual stream
y     SSM output         C h + D_skip x (y_t); the D skip vector is section `L{l}.D.w` (D in Gu & Dao)
z     gate branch        second half of in_proj, gate = SiLU(z) (the multiplicative gate of the Mamba block)
zr    RevIN output       normalised force (x - mu) / sigma of streaming RevIN (Sec. III-A.3)
====  =================  ===========================================================================

Shapes in the kernels use rows = batch * C (channel-minor). Fixed-point formats are written Qf: the integer
holds value * 2^f (Q12 force in newtons, Q16 RevIN output, Q26 Delta, Q30 decay).
"""

from .batched import IntegerStep
from .errors import ImageFormatError, IntegerStepError, KernelInputError, QuantizationError
from .image_format import FirmwareImage, decode_image, encode_image, read_image, write_image
from .image_layout import act_scale, flash_weight_bytes, image_meta, ram_state_bytes, validate_image
from .kernel import IntegerState, StepKernel, Stream, quantize_input
from .reference import ReferenceStep
from .tick_steps import TickStep

__all__ = ["FirmwareImage", "ImageFormatError", "IntegerState", "IntegerStep", "IntegerStepError", "KernelInputError",
           "QuantizationError", "ReferenceStep", "StepKernel", "Stream", "TickStep", "act_scale", "decode_image",
           "encode_image", "flash_weight_bytes", "image_meta", "quantize_input", "ram_state_bytes", "read_image",
           "validate_image", "write_image"]
