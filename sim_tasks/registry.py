"""The simulated tasks by name, with the instruction text a dataset stores for each."""

from __future__ import annotations

from sim_tasks.errors import SimTaskError

TASKS = ("button", "fries")
TASK_TEXT = {"button": "press the three buttons in the order blue, pink, purple",
             "fries": "put exactly three french fries into the box, then stop"}


def make_task(name: str, max_steps: int | None = None):
    """A fresh task simulator by name (``TASKS``); `max_steps` overrides its time limit [policy steps]."""
    if name == "button":
        from sim_tasks.button_task import ButtonTask, ButtonTaskConfig

        return ButtonTask(ButtonTaskConfig() if max_steps is None else ButtonTaskConfig(max_steps=max_steps))
    if name == "fries":
        from sim_tasks.fries_task import FriesTask, FriesTaskConfig

        return FriesTask(FriesTaskConfig() if max_steps is None else FriesTaskConfig(max_steps=max_steps))
    raise SimTaskError(f"task {name!r}: expected one of {', '.join(TASKS)}")
