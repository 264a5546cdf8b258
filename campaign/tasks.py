"""Tasks of a campaign: the (gamma, L, realization) grid, stable identities, seeds, cost model."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Cost model of one realization by the direct method, seconds = C0 + C2 * N**2, measured on
# the development machine (bench/README.md: 3.2 s at L = 257, 0.22 s at L = 129, one core).
COST_C0 = 0.02
COST_C2 = 7.4e-10


@dataclass(frozen=True, order=True)
class Task:
    """One realization of one (gamma, L): the unit of work.

    ``id`` is derived from the parameters alone, so adding values to a spec never renumbers or
    changes the existing tasks.
    """

    L: int
    gamma: float
    realization: int

    @property
    def id(self) -> str:
        return task_id(self.gamma, self.L, self.realization)

    @property
    def N(self) -> int:
        return self.L * self.L


def task_id(gamma, L, realization) -> str:
    """The stable name of a task, e.g. ``L65-g2.2-r3``."""
    return f"L{int(L)}-g{float(gamma)!r}-r{int(realization)}"


def task_seed(master_seed: int, L: int, realization: int) -> int:
    """The threshold seed of realization r at size L (SPEC: common random numbers across gamma).

    A 64-bit integer drawn from ``SeedSequence([master_seed, L, r])``; ``sim.simulate(...,
    seed=task_seed(...))`` and ``fbm-sim --seed`` with it reproduce the task bit for bit.
    """
    state = np.random.SeedSequence([master_seed, L, realization]).generate_state(2, np.uint32)
    return int(state[0]) | (int(state[1]) << 32)


def expected_seconds(L) -> float:
    """Estimated wall time of one task at size L on one core of the reference machine."""
    N = float(L) * float(L)
    return COST_C0 + COST_C2 * N * N


def spec_tasks(spec) -> list[Task]:
    """Every task of a spec, in the canonical order (L, gamma, realization)."""
    return [Task(L, g, r) for L in spec.Ls for g in spec.gammas for r in range(spec.realizations)]
