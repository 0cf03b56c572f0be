"""Simulated Stage-2 tasks (paper Sec. IV-C): sequential button pressing and blind french-fry packing, their
scripted experts and the recording of expert demonstrations. Numpy only: imports the tactile data stage and
nothing that needs torch, so a dataset export or a test can run the tasks without an encoder."""

from sim_tasks.errors import SimTaskError
from sim_tasks.expert_demos import MAX_DEMOS, ExpertDemos, record_expert_demos
from sim_tasks.registry import TASK_TEXT, TASKS, make_task

__all__ = ["MAX_DEMOS", "TASKS", "TASK_TEXT", "ExpertDemos", "SimTaskError", "make_task", "record_expert_demos"]
