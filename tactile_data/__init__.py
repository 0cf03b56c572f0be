"""Tactile data stage: real switch curves (ThereminGoat's data), click model, sensor model, task
generators, recordings I/O and augmentation. Imports nothing from the encoder (data flows one way)."""

from .errors import TactileDataError
from .recordings import Recording, load_recording, load_ticks, resample, save_recording
from .sensor_model import SensorConfig
from .switch_curves import DATA_CREDIT
from .task_generators import TASKS, Episode, GeneratorConfig, generate_batch, generate_episode

__all__ = ["DATA_CREDIT", "TASKS", "Episode", "GeneratorConfig", "Recording", "SensorConfig",
           "TactileDataError", "generate_batch", "generate_episode", "load_recording", "load_ticks", "resample",
           "save_recording"]
