"""mneme: model-based control that remembers.

A Bayesian-last-layer world model (closed-form aleatoric and epistemic uncertainty), a memory of
one model per kind of dynamics met, per-step recognition of the remembered dynamics, and iCEM
MPC over the selected model (:class:`Mpc` plans over dynamics you give, such as a true
simulator). The classes come from the Rust library (``mneme._mneme``);
:mod:`mneme.envs` has the Gymnasium wrappers and :mod:`mneme.bench.reacher` the Reacher
benchmark.
"""

from ._mneme import (
    Agent,
    GoalCost,
    Memory,
    MnemeError,
    Mpc,
    RunRecorder,
    WorldModel,
    default_config,
)

__all__ = [
    "Agent",
    "GoalCost",
    "Memory",
    "MnemeError",
    "Mpc",
    "RunRecorder",
    "WorldModel",
    "default_config",
]
