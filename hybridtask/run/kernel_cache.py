"""A per-process cache of the compiled kernels, keyed by the structure of a system.

The task's numbers (the environment's parameters, the robot's base, tool, damping and
armature) are inputs of the kernels, never constants in them
(``tests/test_parameters_are_inputs.py``): two systems of one structure share the kernels,
each calling them with its own numbers. The structure is what the generated code is made of:
the robot's model as the URDF and the locked joints give it (Pinocchio's serialization), the
contact frame, the environment's expressions (CasADi's serialization of its functions), the
mode mix, the objective and where the libraries are cached. A hit builds no CasADi graph,
generates no code and loads no library: a sweep over numbers pays for them once per worker.
"""

from __future__ import annotations

import hashlib
import shutil
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from hybridtask.model import robot_terms
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.system import ContactSystem
from hybridtask.run.step_kernels import SampleKernels

__all__ = ["CACHE_SIZE", "cache_stats", "cached", "clear", "coupled_kernels",
           "environment_key", "sample_kernels", "structure_key"]

#: kernels kept per process, least recently used dropped first
CACHE_SIZE = 16
K = TypeVar("K")
_kernels: OrderedDict[Hashable, object] = OrderedDict()
_stats = {"hits": 0, "builds": 0}
_env_keys: weakref.WeakKeyDictionary[EnvironmentModel, str] = weakref.WeakKeyDictionary()
_robot_keys: weakref.WeakKeyDictionary[ContactSystem, str] = weakref.WeakKeyDictionary()


def _sha(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode("utf-8", "surrogatepass")).hexdigest()


def environment_key(env: EnvironmentModel) -> str:
    """A SHA-256 of the environment's expressions (its functions of s, ṡ and p)."""
    key = _env_keys.get(env)
    if key is None:
        key = _env_keys[env] = _sha(env._terms_fn.serialize(), env._energy_fn.serialize())
    return key


def structure_key(system: ContactSystem) -> str:
    """A SHA-256 of everything the generated code of ``system`` depends on (not its numbers)."""
    key = _robot_keys.get(system)
    if key is None:
        robot = system.robot
        key = _robot_keys[system] = _sha(robot.unplaced_model.saveToString(),
                                         str(robot.parent_frame_id),
                                         environment_key(system.environment))
    return key


def _where() -> str:
    """Where the kernels come from: the library cache, or CasADi's VM without gcc."""
    return str(robot_terms._cache_dir()) if shutil.which("gcc") else "no gcc"


def cached(key: Hashable, build: Callable[[], K]) -> tuple[K, bool]:
    """The kernel cached under ``key`` (and True), else ``build()``'s, cached (and False)."""
    key = (key, _where())
    found = _kernels.get(key)
    if found is not None:
        _kernels.move_to_end(key)
        _stats["hits"] += 1
        return found, True  # type: ignore[return-value]
    _stats["builds"] += 1
    value = _kernels[key] = build()
    while len(_kernels) > CACHE_SIZE:
        _kernels.popitem(last=False)
    return value, False


def sample_kernels(system: ContactSystem, motion_mask: ArrayLike, objective: str, *,
                   with_control: bool = True, drift_control: bool = True,
                   with_measurement: bool = False) -> SampleKernels:
    """:class:`SampleKernels` of ``system``: built once per structure, then rebound to the
    numbers of each system (:meth:`SampleKernels.rebound`)."""
    key = ("sample", structure_key(system), tuple(np.asarray(motion_mask, dtype=bool).tolist()),
           objective, with_control, drift_control, with_measurement)
    kernels, hit = cached(key, lambda: SampleKernels(system, motion_mask, objective,
                                                     with_control=with_control,
                                                     drift_control=drift_control,
                                                     with_measurement=with_measurement))
    return kernels.rebound(system) if hit else kernels


def coupled_kernels(env: EnvironmentModel, n: int, motion_mask: ArrayLike,
                    objective: str) -> CoupledKernels:
    """:class:`CoupledKernels` of ``env``, built once per structure, rebound to its numbers."""
    key = ("coupled", environment_key(env), n,
           tuple(np.asarray(motion_mask, dtype=bool).tolist()), objective)
    kernels, hit = cached(key, lambda: CoupledKernels(env, n, motion_mask, objective))
    return kernels.rebound(env) if hit else kernels


def cache_stats() -> dict[str, int]:
    """Hits and builds of this process's kernel cache so far."""
    return dict(_stats)


def clear() -> None:
    """Forget every cached kernel (and the counts)."""
    _kernels.clear()
    _stats.update(hits=0, builds=0)
