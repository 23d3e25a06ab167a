"""Regenerate the figures of the README: ``python docs/make_figures.py``.

The paper's crank with a free knob (V-A) on a plant whose crank inertia and mass are 20 %
above the model's: the compiled feedforward torques drift, the hybrid controller (the
inverse-dynamics law on the nominal model with PD on s and PI on λ) tracks.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hybridtask.commands.simulate import SimulationOptions, simulate_task

HERE = Path(__file__).resolve().parent
TASK = HERE.parent / "tasks" / "crank_free_knob.yaml"
PERTURBATION = {"I_c": 1.2, "m_c": 1.2}


def main() -> None:
    runs = {c: simulate_task(TASK, SimulationOptions(controller=c, scale=PERTURBATION))
            for c in ("feedforward", "hybrid")}
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), dpi=100, sharex=True)
    j = list(runs["hybrid"].coordinate_names).index("s_D")
    axes[0].plot(runs["hybrid"].t, runs["hybrid"].s_des[:, j], "k--", lw=1, label="s_D desired")
    for name, r in runs.items():
        axes[0].plot(r.t, r.s[:, j], lw=1.5, label=f"s_D, {name}")
        axes[1].semilogy(r.t, np.maximum(np.abs(r.s[:, j] - r.s_des[:, j]), 1e-12), lw=1.5,
                         label=name)
    axes[0].set_ylabel("crank angle s_D [rad]")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("|s_D − s_D,des| [rad]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].set_title("crank with free knob (paper V-A), plant crank I_c and m_c +20 %")
    fig.tight_layout()
    out = HERE / "crank_perturbed_tracking.png"
    fig.savefig(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
