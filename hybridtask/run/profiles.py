"""Desired profiles of s and λ, shaped by ruckig (docs/model.md#profiles).

Waypoint profiles are chained state-to-state ruckig segments, at rest at each waypoint
(the community ruckig has no offline intermediate waypoints), jerk-limited, and stretched
to the waypoint times when given. Table profiles interpolate (t, value) samples: a cubic
spline for motion (so acceleration exists), linear for forces.
"""

from __future__ import annotations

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
        value, rate, acceleration = self.values(np.array([t], dtype=float))[0]
        return ProfileSample(float(value), float(rate), float(acceleration))

    def values(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """(len(times), 3) array of value, rate, acceleration at ``times`` [s] (vectorized)."""
        t = np.asarray(times, dtype=float)
        out = self._sampler(np.clip(t, 0.0, self.duration))
        after = t > self.duration
        if after.any() and not isinstance(self._sampler, _Constant):  # a constant: the same
            out[after] = (self._sampler.final, 0.0, 0.0)
        return out


class _Sampler:
    final: float  # the value held after the end

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover
        """(len(t), 3) value, rate, acceleration at times ``t`` in [0, duration]."""
        raise NotImplementedError


class _Constant(_Sampler):
    def __init__(self, value: float) -> None:
        self.final = value

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros((len(t), 3))
        out[:, 0] = self.final
        return out


class _Jerk:
    """One ruckig segment (1 DoF, no brake) as arrays: its 7 phases of constant jerk.

    Evaluated as ruckig's ``Trajectory.at_time`` does (the same upper bound on the phases'
    cumulative times and the same Horner form), bit for bit, without a call per time.
    """

    def __init__(self, traj: ruckig.Trajectory) -> None:
        profile = traj.profiles[0][0]
        assert profile.brake.duration == 0.0  # segments start at rest: never a brake phase
        self.duration = float(traj.duration)
        t_sum = np.cumsum(profile.t)  # ruckig's t_sum (a partial sum, in order)
        self.t_sum = t_sum
        self.base = np.concatenate(([0.0], t_sum))  # where phase i starts; 7: after the end
        self.p, self.v, self.a = (np.array(x, dtype=float) for x in (profile.p, profile.v,
                                                                     profile.a))
        self.j = np.append(np.array(profile.j, dtype=float), 0.0)  # after the end: no jerk

    def __call__(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """At ``tau`` in [0, duration] [s]: ruckig's upper bound, then (at the end) its
        "keep constant acceleration" from the last phase's end state."""
        i = np.searchsorted(self.t_sum, tau, side="right")
        dt = tau - self.base[i]
        end = tau >= self.duration
        if end.any():
            i[end], dt[end] = len(self.t_sum), tau[end] - self.duration
        p, v, a, j = self.p[i], self.v[i], self.a[i], self.j[i]
        return np.column_stack((p + dt * (v + dt * (a / 2 + dt * j / 6)),
                                v + dt * (a + dt * j / 2), a + dt * j))


class _Segments(_Sampler):
    """Chained ruckig trajectories, each starting at ``starts[i]``."""

    def __init__(self, starts: list[float], trajectories: list[ruckig.Trajectory],
                 final: float) -> None:
        self.starts = np.array(starts, dtype=float)
        self.segments = [_Jerk(traj) for traj in trajectories]
        self.final = final

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        if len(self.segments) == 1:
            return self.segments[0](np.minimum(t - self.starts[0], self.segments[0].duration))
        out = np.empty((len(t), 3))
        which = np.maximum(np.searchsorted(self.starts, t, side="right") - 1, 0)
        for i, segment in enumerate(self.segments):
            sel = which == i
            if sel.any():
                out[sel] = segment(np.minimum(t[sel] - self.starts[i], segment.duration))
        return out


class _Table(_Sampler):
    def __init__(self, t: NDArray[np.float64], v: NDArray[np.float64], smooth: bool) -> None:
        self.t, self.v = t, v
        self.final = float(v[-1])
        self.spline = None
        if smooth and len(t) > 2:
            from scipy.interpolate import (
                CubicSpline,  # only here: scipy.interpolate is slow to import
            )

            self.spline = CubicSpline(t, v)

    def __call__(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.spline is not None:
            return np.column_stack((self.spline(t), self.spline(t, 1), self.spline(t, 2)))
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        slope = (self.v[i + 1] - self.v[i]) / (self.t[i + 1] - self.t[i])
        return np.column_stack((self.v[i] + slope * (t - self.t[i]), slope, np.zeros(len(t))))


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
