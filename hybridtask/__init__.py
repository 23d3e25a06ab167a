"""hybridtask: task specification and hybrid inverse dynamics for robots in contact with a
dynamic environment, after De Luca & Manes, *Modeling of Robots in Contact with a Dynamic
Environment*, IEEE Trans. Robotics and Automation, 1994.
"""

from typing import Any

__all__ = ["__version__", "sweep"]


def __getattr__(name: str) -> Any:
    """``__version__``, read from the installed metadata on first use (not at import), and
    :func:`hybridtask.study.sweep` (imported on first use)."""
    if name == "sweep":
        from hybridtask.study import sweep

        globals()["sweep"] = sweep
        return sweep
    if name != "__version__":
        raise AttributeError(f"module 'hybridtask' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("hybridtask")
    except PackageNotFoundError:  # running from a source tree that is not installed
        value = "0.1.0"
    globals()["__version__"] = value
    return value
