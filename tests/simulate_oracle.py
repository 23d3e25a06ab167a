"""A readable per-sample simulate loop: the test oracle of the block loop
(:mod:`hybridtask.run.simulation`).

One control sample at a time, as simulate ran before its blocks: the controller's torques
(feedforward: compile's, sample by sample; hybrid: the PI update on the measured λ, the
law (33)/(39) on the nominal model with Pinocchio's terms, the torque QP), the plant's
``substeps`` RK4 steps in one call of :meth:`SampleKernels.steps`, the force measurement
(numpy's least squares through the nominal Y), the energies by Pinocchio, the checks.
"""

from __future__ import annotations

import numpy as np

from hybridtask.commands.compile import compile_samples
from hybridtask.commands.simulate import SimulationOptions, perturbed_task, resolved_options
from hybridtask.control.torque_qp import TorqueQP
from hybridtask.model.coupled_kernels import CoupledKernels
from hybridtask.model.system import build_system
from hybridtask.run.blocks import solve_torques
from hybridtask.run.reference import reference_trajectory, retimed, task_profiles
from hybridtask.run.state import State
from hybridtask.run.step_kernels import SampleKernels
from hybridtask.taskfile.spec import Task


def simulate_per_sample(task: Task, options: SimulationOptions) -> dict[str, np.ndarray]:
    """The time series of a simulation, one control sample at a time (the tracking errors
    over every tracked coordinate and driven λ, of whichever unit)."""
    options = resolved_options(options, task)
    assert options.substeps is not None
    plant_task = perturbed_task(task, options.set, options.scale)
    nominal, plant = build_system(task), build_system(plant_task)
    profiles = retimed(task_profiles(task, nominal.environment), duration=options.duration)
    mask, h = profiles.motion_mask, 1.0 / profiles.rate
    env, robot = plant.environment, plant.robot
    steps = SampleKernels(plant, mask, "min_torque", with_control=False,
                          drift_control=options.drift_control)
    forward = CoupledKernels(env, robot.n, mask, "min_torque")
    law = CoupledKernels(nominal.environment, robot.n, mask, task.task.redundancy.objective)
    qp = TorqueQP(robot.n, -robot.effort_limit, robot.effort_limit)
    fb = task.task.feedback
    driven = np.concatenate((~mask, np.ones(6 - env.e, dtype=bool)))
    tracked = np.concatenate((np.ones(env.k, dtype=bool), mask))
    objective_inputs = law.objective.inputs(task.task.redundancy,
                                            nominal.require_initial_state().q)
    feedforward = (None if options.controller == "hybrid" else
                   (sample.control.u for sample in compile_samples(nominal, profiles)))
    init = plant.require_initial_state()
    x = State(init.q, init.qdot, init.s, init.sdot)
    E0 = plant.energies(*x)
    coupling = 0.0
    velocity = plant.velocity_residual(robot.terms(x.q, x.qdot), env.terms(x.s, x.sdot),
                                       x.qdot, x.sdot)
    integral = np.zeros(len(driven))
    measured = np.zeros(len(driven))
    work = np.zeros(4)
    rows: dict[str, list[np.ndarray]] = {}
    for i, ref in enumerate(reference_trajectory(profiles, nominal.environment,
                                                 forces=False)):
        lam_des = np.concatenate((ref.lambda_A_profile, ref.lambda_R))
        if feedforward is not None:
            u = next(feedforward)
        else:  # the PI update, then the law on the nominal model at the measured state
            error = np.where(driven, np.nan_to_num(lam_des) - measured, 0.0)
            integral = integral + error * h
            cmd = np.nan_to_num(lam_des) + fb.kp_force * error + fb.ki_force * integral
            d = nominal.environment.d
            ctl = law.control(nominal.robot.terms(x.q, x.qdot), x.s, x.sdot, ref.s, ref.sdot,
                              ref.sddot_hold, fb.kp, fb.kd, cmd[:d], cmd[d:], x.q, x.qdot,
                              objective_inputs)
            u = solve_torques(qp, ctl).u
        x_next, fd, step_work, drift, velocity_next = steps.steps(
            x, u, h / options.substeps, options.substeps)
        E = plant.energies(*x)
        lam = np.concatenate((fd.lambda_A, fd.lambda_R))
        residual = (work[0] - (E[0] - E0[0]) - work[1] - work[2],
                    work[2] - (E[1] - E0[1]) - work[3])
        values = {"t": ref.t, "s": x.s, "sdot": x.sdot, "q": x.q, "qdot": x.qdot, "u": u,
                  "lam": lam, "F": fd.F, "coupling": coupling, "velocity": velocity,
                  "energy": work.copy(), "energy_residual": np.array(residual),
                  "sim_s_tracking": np.max(np.abs(x.s - ref.s)[tracked], initial=0.0),
                  "sim_lambda_tracking": np.max(np.abs(lam - np.nan_to_num(lam_des))[driven],
                                                initial=0.0)}
        for key, value in values.items():
            rows.setdefault(key, []).append(np.asarray(value, dtype=float))
        if i == profiles.samples - 1:
            break
        work = work + step_work
        x, coupling, velocity = x_next, drift, velocity_next
        if feedforward is None:  # the plant's wrench at the new state, through the model's Y
            F, _ = forward.forward(robot.terms(x.q, x.qdot), x.s, x.sdot, u)
            et = nominal.environment.terms(x.s, x.sdot)
            measured = np.linalg.lstsq(np.column_stack((et.Y_A, et.Y_R)), F.F, rcond=None)[0]
    return {key: np.array(v) for key, v in rows.items()}


__all__ = ["simulate_per_sample"]
