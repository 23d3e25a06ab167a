"""hybridtask: task specification and hybrid inverse dynamics for robots in contact with a
dynamic environment, after De Luca & Manes, *Modeling of Robots in Contact with a Dynamic
Environment*, IEEE Trans. Robotics and Automation, 1994.

The Python API is the command line's, function for function::

    import hybridtask

    task = hybridtask.load_task("tasks/crank_free_knob.yaml")   # a path, YAML text or a dict
    report = hybridtask.validate(task)                           # hybridtask validate
    result = hybridtask.compile(task, "crank.mcap", arrays=True) # hybridtask compile
    result.trajectory.u                                          # (N, n) torques [N·m]
    run = hybridtask.simulate(task, hybridtask.SimulationOptions(controller="hybrid"))
    log = hybridtask.read_log("crank.mcap")                      # the same arrays, from the log

Every name is imported on first use, so ``import hybridtask`` (and ``hybridtask --version``)
loads none of the numerical libraries.
"""

from importlib import import_module
from typing import Any

__all__ = [
    "HybridTaskError",
    "SimulationOptions",
    "TaskFileError",
    "Trajectory",
    "__version__",
    "compile",
    "load_task",
    "read_log",
    "simulate",
    "sweep",
    "validate",
]

#: public name -> (module, attribute)
_EXPORTS = {
    "HybridTaskError": ("hybridtask.errors", "HybridTaskError"),
    "SimulationOptions": ("hybridtask.commands.simulate", "SimulationOptions"),
    "TaskFileError": ("hybridtask.errors", "TaskFileError"),
    "Trajectory": ("hybridtask.trajectory", "Trajectory"),
    "compile": ("hybridtask.commands.compile", "compile_task"),
    "load_task": ("hybridtask.taskfile.parse", "load_task"),
    "read_log": ("hybridtask.trajectory", "read_trajectory"),
    "simulate": ("hybridtask.commands.simulate", "simulate_task"),
    "sweep": ("hybridtask.study", "sweep"),
    "validate": ("hybridtask.commands.validate", "validate_task"),
}


def __getattr__(name: str) -> Any:
    """The public names, imported on first use; ``__version__`` from the installed metadata."""
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value: Any = version("hybridtask")
        except PackageNotFoundError:  # running from a source tree that is not installed
            value = "0.1.0"
    elif name in _EXPORTS:
        module, attribute = _EXPORTS[name]
        value = getattr(import_module(module), attribute)
    else:
        raise AttributeError(f"module 'hybridtask' has no attribute {name!r}; its API: "
                             f"{', '.join(__all__)}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
