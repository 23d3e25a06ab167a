"""The run loop of compile and simulate: a source of blocks of samples, then observers
(docs/model.md#the-two-loops-compile-and-simulate).

A block is the unit: its source computes it in compiled code (compile: the law, the torques
and the step chained, :func:`hybridtask.run.blocks.compile_blocks`; simulate: the
controller's torques and the plant's steps, :mod:`hybridtask.run.simulation`), and each
observer consumes its arrays (checks, energy, peaks, the MCAP log, the time series). Python
touches a block once per observer, never a sample.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from hybridtask.outputs import raise_if_interrupted
from hybridtask.run.reference import ReferenceBlock

__all__ = ["Observer", "PlantBlock", "Progress", "SizedBlock", "run_blocks"]

Array = NDArray[np.float64]
Progress = Callable[[int, int], None]


class SizedBlock(Protocol):
    def __len__(self) -> int: ...


B = TypeVar("B", bound=SizedBlock, contravariant=True)
S = TypeVar("S", bound=SizedBlock)


class Observer(Protocol[B]):
    """Something that consumes the blocks of a run, in order."""

    def add(self, block: B) -> None: ...


def run_blocks(blocks: Iterable[S], observers: Sequence[Observer[S]], total: int,
               progress: Progress | None = None) -> int:
    """Every block of ``blocks`` to every observer in turn, then ``progress(done, total)``;
    an interrupt is raised between blocks. Returns the samples done."""
    done = 0
    for block in blocks:
        raise_if_interrupted()
        for observer in observers:
            observer.add(block)
        done += len(block)
        if progress is not None:
            progress(done, total)
    return done


@dataclass
class PlantBlock:
    """Consecutive control samples of a simulation, one row per sample."""

    reference: ReferenceBlock
    start: dict[str, Array]  # the plant's state at each sample: q, qdot, s, sdot
    u: Array  # (N, n) the torques held over the period after the sample [N·m]
    step: dict[str, Array]  # at the sample under u: qddot, sddot, lambda (λ_A; λ_R), F
    works: Array  # (N, 4) over each period, (N − 1, 4) when the block ends the run [J]
    coupling: Array  # (N,) the drift left by the step to the sample, before restoration
    velocity_residual: Array  # (N,) ‖J q̇ − T ṡ‖ (15) at the sample
    last: bool  # the run's last sample is the block's last row
    checks: dict[str, Array]  # each per-sample check's value at each row

    def __len__(self) -> int:
        return len(self.u)

    @property
    def t(self) -> Array:
        return self.reference.t
