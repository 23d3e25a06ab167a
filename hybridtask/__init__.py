"""hybridtask: task specification and hybrid inverse dynamics for robots in contact with a
dynamic environment, after De Luca & Manes, *Modeling of Robots in Contact with a Dynamic
Environment*, IEEE Trans. Robotics and Automation, 1994.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hybridtask")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
