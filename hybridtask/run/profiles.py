"""Desired profiles of s and λ, shaped by ruckig (docs/model.md#profiles).

Waypoint profiles are chained state-to-state ruckig segments, at rest at each waypoint
(the community ruckig has no offline intermediate waypoints), jerk-limited, and stretched
to the waypoint times when given. Table profiles interpolate (t, value) samples: a cubic
spline for motion (so acceleration exists), linear for forces.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import ruckig
from numpy.typing import NDArray

from hybridtask.errors import TaskFileError
from hybridtask.taskfile.expressions import evaluate_constant
from hybridtask.taskfile.spec import ProfileSpec

__all__ = ["Profile", "ProfileSample", "constant_profile", "shape_profile"]


@dataclass(frozen=True)
class ProfileSample:
    """Value, first and second time derivative of a profile at one time."""

    value: float
    rate: float
    acceleration: float


class Profile:
    """A shaped 1-D profile on [0, duration], held at its final value afterwards."""

    def __init__(self, name: str, duration: float, sampler: _Sampler) -> None:
        self.name = name
        self.duration = duration
        self._sampler = sampler

    def at(self, t: float) -> ProfileSample:
        """Value, rate and acceleration at time ``t`` [s]."""
        return self._sampler(min(max(t, 0.0), self.duration), t > self.duration)

    def values(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """(len(times), 3) array of value, rate, acceleration."""
        return np.array([tuple(vars(self.at(float(t))).values()) for t in times])


class _Sampler:
    def __call__(self, t: float, after_end: bool) -> ProfileSample:  # pragma: no cover
        raise NotImplementedError


class _Constant(_Sampler):
    def __init__(self, value: float) -> None:
        self.value = value

    def __call__(self, t: float, after_end: bool) -> ProfileSample:
        return ProfileSample(self.value, 0.0, 0.0)


class _Segments(_Sampler):
    """Chained ruckig trajectories, each starting at ``starts[i]``."""

    def __init__(self, starts: list[float], trajectories: list[ruckig.Trajectory],
                 final: float) -> None:
        self.starts = list(starts)
        self.trajectories = trajectories
        self.final = final

    def __call__(self, t: float, after_end: bool) -> ProfileSample:
        if after_end or not self.trajectories:
            return ProfileSample(self.final, 0.0, 0.0)
        i = max(bisect.bisect_right(self.starts, t) - 1, 0)
        traj = self.trajectories[i]
        tau = min(t - self.starts[i], traj.duration)
        p, v, a = traj.at_time(tau)
        return ProfileSample(float(p[0]), float(v[0]), float(a[0]))


class _Table(_Sampler):
    def __init__(self, t: NDArray[np.float64], v: NDArray[np.float64], smooth: bool) -> None:
        self.t, self.v = t, v
        self.spline = None
        if smooth and len(t) > 2:
            from scipy.interpolate import (
                CubicSpline,  # only here: scipy.interpolate is slow to import
            )

            self.spline = CubicSpline(t, v)

    def __call__(self, t: float, after_end: bool) -> ProfileSample:
        if after_end:
            return ProfileSample(float(self.v[-1]), 0.0, 0.0)
        if self.spline is not None:
            return ProfileSample(float(self.spline(t)), float(self.spline(t, 1)),
                                 float(self.spline(t, 2)))
        i = min(max(int(np.searchsorted(self.t, t, side="right")) - 1, 0), len(self.t) - 2)
        slope = (self.v[i + 1] - self.v[i]) / (self.t[i + 1] - self.t[i])
        return ProfileSample(float(self.v[i] + slope * (t - self.t[i])), float(slope), 0.0)


def constant_profile(name: str, value: float) -> Profile:
    """A profile that holds ``value`` (the default for s_K and λ_R)."""
    return Profile(name, 0.0, _Constant(value))


def _limits(spec: ProfileSpec) -> tuple[float, float, float]:
    missing = [k for k in ("max_velocity", "max_acceleration", "max_jerk")
               if getattr(spec, k) is None]
    if missing:
        raise TaskFileError(spec.location, f"a waypoint profile needs {', '.join(missing)} "
                            "(ruckig shapes it jerk-limited); or give `samples` instead")
    lim = (spec.max_velocity, spec.max_acceleration, spec.max_jerk)
    for key, value in zip(("max_velocity", "max_acceleration", "max_jerk"), lim, strict=True):
        assert value is not None
        if not value > 0:
            loc = spec.field_locations.get(key, spec.location)
            raise TaskFileError(loc, f"{key} must be positive, got {value}")
    return lim  # type: ignore[return-value]


def _segment(a: float, b: float, limits: tuple[float, float, float],
             minimum_duration: float | None, spec: ProfileSpec) -> ruckig.Trajectory:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [a], [b]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = ([x] for x in limits)
    if minimum_duration is not None:
        inp.minimum_duration = minimum_duration
    traj = ruckig.Trajectory(1)
    try:
        result = otg.calculate(inp, traj)
    except Exception as e:  # ruckig.RuckigError (an Exception) or RuntimeError on bad input
        raise TaskFileError(spec.location, f"ruckig cannot shape the segment {a:g} -> {b:g} of "
                            f"'{spec.name}' under the limits {limits}: {e}") from e
    if result != ruckig.Result.Working or not math.isfinite(traj.duration):
        raise TaskFileError(spec.location, f"ruckig cannot shape the segment {a:g} -> {b:g} of "
                            f"'{spec.name}' under the limits {limits}: {result}")
    return traj


def shape_profile(spec: ProfileSpec, parameters: Mapping[str, float], *, smooth: bool,
                  initial: float | None = None) -> Profile:
    """Shape one profile; ``initial`` (motion) is the value the first waypoint must equal."""
    if spec.waypoints is not None:
        values = [evaluate_constant(w, parameters) for w in spec.waypoints]
        if initial is not None and abs(values[0] - initial) > 1e-9 * max(1.0, abs(initial)):
            raise TaskFileError(spec.waypoints[0].location,
                                f"the first waypoint of '{spec.name}' is {values[0]:g} but the "
                                f"coordinate's initial value is {initial:g}")
        if len(values) == 1:
            return constant_profile(spec.name, values[0])
        limits = _limits(spec)
        starts, trajs, t = [], [], 0.0
        times = spec.times
        for i, (a, b) in enumerate(itertools.pairwise(values)):
            wanted = None if times is None else times[i] - t
            traj = _segment(a, b, limits, wanted, spec)
            if wanted is not None and traj.duration > wanted + 1e-9:
                loc = spec.field_locations.get(f"times[{i}]", spec.location)
                needed = _segment(a, b, limits, None, spec).duration
                raise TaskFileError(loc, f"segment {i + 1} of '{spec.name}' ({a:g} -> {b:g}) "
                                    f"must take {wanted:.6g} s but needs at least "
                                    f"{needed:.6g} s under its limits")
            starts.append(t)
            trajs.append(traj)
            t += traj.duration if wanted is None else wanted
        return Profile(spec.name, t, _Segments(starts, trajs, values[-1]))
    table = _table(spec)
    t_arr, v_arr = table[:, 0], table[:, 1]
    if initial is not None and abs(v_arr[0] - initial) > 1e-9 * max(1.0, abs(initial)):
        raise TaskFileError(spec.location, f"the first sample of '{spec.name}' is {v_arr[0]:g} "
                            f"but the coordinate's initial value is {initial:g}")
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # reported below, not warned
            sampler = _Table(t_arr, v_arr, smooth)
    except ValueError as e:  # scipy's CubicSpline: its rates overflow
        where = spec.field_locations.get("csv") or spec.field_locations.get("samples")
        raise TaskFileError(where or spec.location, f"the cubic spline through the samples of "
                            f"'{spec.name}' overflows (its rates are not finite): the values "
                            "are too large or too close in time for a motion profile") from e
    return Profile(spec.name, float(t_arr[-1]), sampler)


def _table(spec: ProfileSpec) -> NDArray[np.float64]:
    """The (t, value) table of a profile (inline, or read from its CSV by the parser)."""
    assert spec.samples is not None
    table = np.array(spec.samples, dtype=float).reshape(-1, 2)
    if len(table) < 2:
        raise TaskFileError(spec.location, f"profile '{spec.name}' needs at least 2 samples")
    return table
