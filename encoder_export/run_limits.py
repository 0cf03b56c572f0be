"""Limits of the run sizes a user sets for an export (each run keeps per-tick states of its rollouts in memory).

Model sizes are limited by `integer_step.limits` (through FirmwareProfile); these bound the work of one export.
"""

from __future__ import annotations

MAX_TICKS = 100_000             # parity and accuracy rollouts, calibration streams: 100 Hz ticks
MIN_STREAM_TICKS = 500          # the data generator's shortest episode
MAX_CALIB_STREAMS = 64
MAX_EVAL_EPISODES = 256
