"""The desired trajectory a block at a time (hybridtask.run.reference.reference_blocks) equals
the per-sample numpy implementation it replaced (tests/reference_oracle.py); profiles
evaluated on arrays equal ruckig's and scipy's evaluation one time at a time."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import reference_oracle
import ruckig
from conftest import BUILTIN_TASKS, TASKS, load_builtin
from helpers import with_parameters

from hybridtask.errors import NonFiniteError, SingularEnvironmentError
from hybridtask.model.environment import EnvironmentModel
from hybridtask.run import kernel_cache, reference
from hybridtask.run.profiles import _Jerk, _Table
from hybridtask.run.reference import (
    ReferenceSample,
    reference_blocks,
    reference_trajectory,
    task_profiles,
)
from hybridtask.taskfile import load_task

TOL = 1e-12  # relative, per field


def _setup(task):  # type: ignore[no-untyped-def]
    env = EnvironmentModel(task.environment, task.parameters)
    return env, task_profiles(task, env)


def _assert_same(got: list[ReferenceSample], expected: list[ReferenceSample]) -> None:
    assert len(got) == len(expected)
    for field in ReferenceSample._fields:
        a = np.array([getattr(x, field) for x in got], dtype=float)
        b = np.array([getattr(x, field) for x in expected], dtype=float)
        finite = b[np.isfinite(b)]
        scale = max(1.0, float(np.max(np.abs(finite)))) if finite.size else 1.0
        np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL * scale, equal_nan=True,
                                   err_msg=field)


ORACLE_RATE = 100.0  # [Hz]


@pytest.mark.parametrize("path", BUILTIN_TASKS, ids=lambda p: p.stem)
@pytest.mark.parametrize("forces", [True, False])
def test_every_builtin_task_equals_the_oracle(path, forces: bool) -> None:  # type: ignore[no-untyped-def]
    """The whole task at 100 Hz (the oracle costs ~1 ms a sample where it integrates)."""
    env, profiles = _setup(load_task(path))
    got = list(reference_trajectory(profiles, env, forces=forces, rate=ORACLE_RATE))
    _assert_same(got, list(reference_oracle.reference_trajectory(profiles, env, forces=forces,
                                                                 rate=ORACLE_RATE)))
    if forces or not profiles.motion_mask.all():
        assert np.all(np.isfinite([x.lambda_A for x in got]))
    else:
        assert np.all(np.isnan([x.lambda_A for x in got]))


@pytest.mark.parametrize("name", ["drawer_friction", "valve_torque", "crank_free_knob"])
def test_blocks_of_any_size_give_the_same_samples(name: str) -> None:
    """Block boundaries (and a last block shorter than the others) change nothing."""
    env, profiles = _setup(load_builtin(name))
    whole = list(reference_trajectory(profiles, env))
    blocks = list(reference_blocks(profiles, env, block=97))
    assert [len(b.t) for b in blocks[:-1]] == [97] * (len(blocks) - 1)
    assert 0 < len(blocks[-1].t) <= 97
    samples = [b.sample(i) for b in blocks for i in range(len(b.t))]
    _assert_same(samples, whole)


def test_other_rate_equals_the_oracle() -> None:
    env, profiles = _setup(load_builtin("valve_torque"))
    _assert_same(list(reference_trajectory(profiles, env, rate=333.0)),
                 list(reference_oracle.reference_trajectory(profiles, env, rate=333.0)))


def test_other_numbers_generate_the_same_code(monkeypatch: pytest.MonkeyPatch) -> None:
    """The parameters p and h are inputs: another drawer runs the same code, and its numbers
    act (evaluated uncompiled, by CasADi's virtual machine)."""
    built: list[ca.Function] = []

    def capture(fns: list[ca.Function]) -> list[ca.Function]:
        built.extend(fns)
        return list(fns)

    monkeypatch.setattr(reference, "compiled_functions", capture)
    task = load_builtin("drawer_friction")
    runs = []
    for t in (task, with_parameters(task, m_d=4.5, F_c=2.0, b_d=7.0)):
        kernel_cache.clear()  # build each (a sweep would reuse the first: the same code)
        env, profiles = _setup(t)
        got = list(reference_trajectory(profiles, env, rate=ORACLE_RATE))
        _assert_same(got, list(reference_oracle.reference_trajectory(profiles, env,
                                                                     rate=ORACLE_RATE)))
        runs.append(np.array([x.s for x in got]))
    kernel_cache.clear()  # the uncompiled kernels are no other test's
    sources = []
    for fn in built:
        generator = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
        generator.add(fn)
        sources.append(generator.dump())
    assert len(sources) == 2 and sources[0] == sources[1]
    assert np.max(np.abs(runs[0] - runs[1])) > 1e-3


def _variant(tmp_path, name: str, *replacements: tuple[str, str]):  # type: ignore[no-untyped-def]
    text = (TASKS / f"{name}.yaml").read_text()
    text = text.replace("urdf: robots/", f"urdf: {TASKS}/robots/")
    for old, new in replacements:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return load_task(path)


def _until_error(it):  # type: ignore[no-untyped-def]
    samples = []
    with pytest.raises(SingularEnvironmentError) as info:
        for x in it:
            samples.append(x)
    return samples, info.value


def test_singular_mix_of_a_motion_driven_coordinate(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """T_DᵀY_A = 0 from s_D = 1 on: stopped at that sample, as before, with its time."""
    task = _variant(tmp_path, "crank_free_knob",
                    ('f_t:  [0, "-sin(s_D)", "cos(s_D)"',
                     'f_t:  [0, "-sin(s_D)*max(0, 1 - s_D)", "cos(s_D)*max(0, 1 - s_D)"'))
    env, profiles = _setup(task)
    got, error = _until_error(reference_trajectory(profiles, env))
    expected, oracle_error = _until_error(reference_oracle.reference_trajectory(profiles, env))
    _assert_same(got, expected)
    assert 300 < len(got) < profiles.samples
    assert error.time == oracle_error.time == pytest.approx(len(got) / profiles.rate)
    assert str(error) == str(oracle_error)
    assert "T_DᵀY_A" in str(error) and "σ = [0.]" in str(error)


def test_singular_mix_of_a_force_driven_coordinate(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """B_E drops to 0 just before s_D = 0.3, reached within an RK4 step: stopped after the
    step's sample, at the time of the stage that meets it."""
    task = _variant(tmp_path, "valve_torque",
                    ('kinetic: "0.5*I_c*s_D_dot^2"',
                     'kinetic: "0.5*I_c*min(1, max(0, (0.3 - s_D)*1e6))*s_D_dot^2"'))
    env, profiles = _setup(task)
    got, error = _until_error(reference_trajectory(profiles, env))
    expected, _ = _until_error(reference_oracle.reference_trajectory(profiles, env))
    _assert_same(got, expected)
    assert 1 < len(got) < profiles.samples
    assert error.time is not None
    assert got[-1].t < error.time <= got[-1].t + 1.0 / profiles.rate + 1e-12
    assert "B_E is not positive definite" in str(error)


@pytest.mark.parametrize("limits, minimum", [((1.0, 2.0, 10.0), None), ((1.0, 2.0, 10.0), 3.0),
                                             ((20.0, 100.0, 2000.0), None),
                                             ((3.0, 1.0, 50.0), 2.5)])
def test_ruckig_segments_on_arrays_equal_at_time(limits, minimum) -> None:  # type: ignore[no-untyped-def]
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.target_position = [0.3], [-1.7]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = ([x] for x in limits)
    if minimum is not None:
        inp.minimum_duration = minimum
    assert otg.calculate(inp, traj) == ruckig.Result.Working
    phases = np.cumsum(traj.profiles[0][0].t)
    tau = np.concatenate((np.linspace(0.0, traj.duration, 20001), phases, [traj.duration]))
    tau = np.minimum(tau, traj.duration)
    expected = np.array([np.ravel(traj.at_time(float(x))[:3]) for x in tau])
    np.testing.assert_array_equal(_Jerk(traj)(tau), expected)


@pytest.mark.parametrize("smooth", [True, False])
def test_tables_on_arrays_equal_one_time_at_a_time(smooth: bool) -> None:
    t = np.array([0.0, 0.4, 1.0, 1.7, 2.0])
    v = np.array([0.0, 1.0, -0.5, 0.25, 0.0])
    table = _Table(t, v, smooth)
    times = np.linspace(0.0, 2.0, 1001)
    got = table(times)
    for x, row in zip(times, got, strict=True):
        if smooth:
            assert table.spline is not None
            expected = [table.spline(x), table.spline(x, 1), table.spline(x, 2)]
        else:
            i = min(max(int(np.searchsorted(t, x, side="right")) - 1, 0), len(t) - 2)
            slope = (v[i + 1] - v[i]) / (t[i + 1] - t[i])
            expected = [v[i] + slope * (x - t[i]), slope, 0.0]
        np.testing.assert_array_equal(row, np.array(expected, dtype=float))


def test_a_term_not_finite_is_blamed_as_before(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """∂P_E/∂s_D is NaN once the drawer opens past 5 cm: the same NonFiniteError, after the
    same samples, as the per-sample implementation."""
    task = _variant(tmp_path, "drawer_friction",
                    ('kinetic: "0.5*m_d*s_D_dot^2"',
                     'kinetic: "0.5*m_d*s_D_dot^2"\n    potential: "1e-9*sqrt(0.05 - s_D)"'))
    env, profiles = _setup(task)
    results = []
    for run in (reference_trajectory, reference_oracle.reference_trajectory):
        samples = []
        with pytest.raises(NonFiniteError) as info:
            for x in run(profiles, env):
                samples.append(x)
        results.append((samples, info.value))
    (got, error), (expected, oracle_error) = results
    _assert_same(got, expected)
    assert 1 < len(got) < profiles.samples
    assert str(error) == str(oracle_error) and "sqrt(0.05 - s_D)" in str(error)


def test_regular_mix_in_closed_form_agrees_with_the_svd() -> None:
    """The 2×2 regularity test of the mix (σ_min > 1e-12 σ_max, closed form) decides as the
    SVD does, on matrices of every scale and with σ_min/σ_max on both sides of 1e-12."""
    from hybridtask.run.reference import _regular, _singular_values

    rng = np.random.default_rng(7)
    n = 4000
    u = np.linalg.qr(rng.standard_normal((n, 2, 2)))[0]
    v = np.linalg.qr(rng.standard_normal((n, 2, 2)))[0]
    ratio = 10.0 ** rng.uniform(-14.0, -10.0, n)
    ratio[: n // 4] = 10.0 ** rng.uniform(-3.0, 0.0, n // 4)
    scale = 10.0 ** rng.uniform(-4.0, 4.0, n)
    sigma = np.stack((scale, scale * ratio), axis=1)
    A = u @ (sigma[:, :, None] * v)
    sv = _singular_values(A)
    expected = sv[:, -1] > 1e-12 * sv[:, 0]
    assert expected.any() and not expected.all()
    # away from the threshold by the SVD's own rounding, both decide alike
    clear = np.abs(np.log10(sv[:, -1] / sv[:, 0]) + 12.0) > 1e-3
    assert np.array_equal(_regular(A)[clear], expected[clear])
    special = np.array([[[np.nan, 0.0], [0.0, 1.0]], [[np.inf, 0.0], [0.0, 1.0]],
                        np.zeros((2, 2)), np.eye(2)])
    assert _regular(special).tolist() == [False, False, False, True]
