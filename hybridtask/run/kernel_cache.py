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
from collections.abc import Hashable
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from hybridtask.model import robot_terms
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.environment import EnvironmentModel
from hybridtask.model.system import ContactSystem
from hybridtask.run.step_kernels import SampleKernels

__all__ = ["CACHE_SIZE", "cache_stats", "clear", "coupled_kernels", "sample_kernels",
           "structure_key"]

#: kernels kept per process, least recently used dropped first
CACHE_SIZE = 8
K = TypeVar("K")
_sample: OrderedDict[Hashable, SampleKernels] = OrderedDict()
_coupled: OrderedDict[Hashable, CoupledKernels] = OrderedDict()
_stats = {"hits": 0, "builds": 0}
_env_keys: weakref.WeakKeyDictionary[EnvironmentModel, str] = weakref.WeakKeyDictionary()
_robot_keys: weakref.WeakKeyDictionary[ContactSystem, str] = weakref.WeakKeyDictionary()


def _sha(*parts: str) -> str:
    return hashlib.sha256("\0".join(parts).encode("utf-8", "surrogatepass")).hexdigest()


def _environment_key(env: EnvironmentModel) -> str:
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
                                         _environment_key(system.environment))
    return key


def _where() -> str:
    """Where the kernels come from: the library cache, or CasADi's VM without gcc."""
    return str(robot_terms._cache_dir()) if shutil.which("gcc") else "no gcc"


def _get(cache: OrderedDict[Hashable, K], key: Hashable) -> K | None:
    found = cache.get(key)
    if found is not None:
        cache.move_to_end(key)
        _stats["hits"] += 1
    return found


def _put(cache: OrderedDict[Hashable, K], key: Hashable, value: K) -> K:
    _stats["builds"] += 1
    cache[key] = value
    while len(cache) > CACHE_SIZE:
        cache.popitem(last=False)
    return value


def sample_kernels(system: ContactSystem, motion_mask: ArrayLike, objective: str, *,
                   with_control: bool = True, drift_control: bool = True) -> SampleKernels:
    """:class:`SampleKernels` of ``system``: built once per structure, then rebound to the
    numbers of each system (:meth:`SampleKernels.rebound`)."""
    key = (structure_key(system), tuple(np.asarray(motion_mask, dtype=bool).tolist()),
           objective, with_control, drift_control, _where())
    found = _get(_sample, key)
    if found is None:
        return _put(_sample, key, SampleKernels(system, motion_mask, objective,
                                                with_control=with_control,
                                                drift_control=drift_control))
    return found.rebound(system)


def coupled_kernels(env: EnvironmentModel, n: int, motion_mask: ArrayLike,
                    objective: str) -> CoupledKernels:
    """:class:`CoupledKernels` of ``env``, built once per structure, rebound to its numbers."""
    key = (_environment_key(env), n, tuple(np.asarray(motion_mask, dtype=bool).tolist()),
           objective)
    found = _get(_coupled, key)
    if found is None:
        return _put(_coupled, key, CoupledKernels(env, n, motion_mask, objective))
    return found.rebound(env)


def cache_stats() -> dict[str, int]:
    """Hits and builds of this process's kernel cache so far."""
    return dict(_stats)


def clear() -> None:
    """Forget every cached kernel (and the counts)."""
    _sample.clear()
    _coupled.clear()
    _stats.update(hits=0, builds=0)
