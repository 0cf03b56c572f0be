"""The simulated tasks by name, with the instruction text a dataset stores for each, at a policy rate."""

from __future__ import annotations

from dataclasses import fields

from sim_tasks.errors import SimTaskError

TASKS = ("button", "fries", "cloth")
TASK_TEXT = {"button": "press the three buttons in the order blue, pink, purple",
             "fries": "put exactly three french fries into the box, then stop",
             "cloth": "fold the garment top, bottom, right, left, then put it into the basket"}
SENSOR_RATE_HZ = 100
POLICY_HZ = (1, 10)
# default time limits [decisions] per policy rate: about twice the scripted expert's longest episode
DEFAULT_MAX_STEPS = {("button", 1): 40, ("button", 10): 70, ("fries", 1): 45, ("fries", 10): 70,
                     ("cloth", 1): 60, ("cloth", 10): 300}


def make_task(name: str, max_steps: int | None = None, policy_hz: int = 10, **config):
    """A fresh task simulator by name (``TASKS``) deciding at `policy_hz` (1: the paper's System 2, one action
    chunk of 100 ticks per decision; 10: 10 ticks); `max_steps` overrides its time limit [decisions], `config`
    any other field of the task's config dataclass (e.g. ``click_drop_frac`` of the button)."""
    if name not in TASKS:
        raise SimTaskError(f"task {name!r}: expected one of {', '.join(TASKS)}")
    if policy_hz not in POLICY_HZ:
        raise SimTaskError(f"policy_hz {policy_hz!r}: expected one of {POLICY_HZ}")
    if name == "button":
        from sim_tasks import button_task as module
        task_cls, cfg_cls = module.ButtonTask, module.ButtonTaskConfig
    elif name == "fries":
        from sim_tasks import fries_task as module
        task_cls, cfg_cls = module.FriesTask, module.FriesTaskConfig
    else:
        from sim_tasks import cloth_task as module
        task_cls, cfg_cls = module.ClothTask, module.ClothTaskConfig
    known = {f.name for f in fields(cfg_cls)} - {"ticks_per_step", "max_steps"}
    unknown = sorted(set(config) - known)
    if unknown:
        raise SimTaskError(f"task {name!r}: unknown config field(s) {', '.join(unknown)}; expected some of "
                           f"{', '.join(sorted(known))}")
    return task_cls(cfg_cls(ticks_per_step=SENSOR_RATE_HZ // policy_hz,
                            max_steps=DEFAULT_MAX_STEPS[name, policy_hz] if max_steps is None else max_steps,
                            **config))
