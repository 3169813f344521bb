"""Type stubs of the Rust extension ``mneme._mneme`` (re-exported by ``mneme``)."""

from os import PathLike
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Config = Union[dict, str, PathLike, None]
Path = Union[str, PathLike]

class MnemeError(ValueError):
    """An error from mneme (bad shapes, non-finite values, bad settings, corrupt files)."""

def default_config() -> dict:
    """The agent's default settings, as the dict ``Agent(config=...)`` accepts."""

class GoalCost:
    """``sum_k (obs[indices[k]] - goal[k])^2 + action_weight * |u|^2``; the goal fixed
    (``goal``), read from the observation (``goal_indices``) or given to ``act``."""

    def __init__(
        self,
        indices: Sequence[int],
        *,
        goal: Optional[Sequence[float]] = None,
        goal_indices: Optional[Sequence[int]] = None,
        action_weight: float = 0.0,
    ) -> None: ...
    @property
    def indices(self) -> list[int]: ...

CostFn = Callable[[np.ndarray, np.ndarray], ArrayLike]
"""``f(states (N, obs_dim) float32, actions (N, action_dim) float32) -> N costs``, called once
per predicted step for the whole population."""

class Agent:
    """A memory of world models, per-step selection of the remembered dynamics, MPC over the
    selected model and the end-of-episode memory update. Explores while the memory is empty.

    ``config``: a dict of the experiment TOML's agent keys, a TOML path, or None (defaults).
    ``seed`` overrides the config's. ``angle_dims``: observation components that are angles
    (the models see their cosine and sine). ``memory``: a ``Memory`` or a memory folder to
    start from. With a callable cost the population is one rollout chunk.
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        action_low: ArrayLike,
        action_high: ArrayLike,
        cost: Union[GoalCost, CostFn],
        *,
        config: Config = None,
        seed: Optional[int] = None,
        angle_dims: Optional[Sequence[int]] = None,
        memory: Union["Memory", Path, None] = None,
    ) -> None: ...
    def act(self, obs: ArrayLike, goal: Optional[ArrayLike] = None) -> np.ndarray:
        """The action (float64, within the bounds) for observation ``obs``."""
    def observe(self, obs: ArrayLike, action: ArrayLike, next_obs: ArrayLike) -> None:
        """Records one transition (after every step)."""
    def end_episode(self) -> dict[str, Any]:
        """Ends the episode: ``{"action": "merged"|"inserted", "block", "reason", "tests",
        "faults"}`` (``faults``: the numerical faults met in the episode, blocks that skipped a
        step), and ``"absorbed"`` (``{"block", "into", "reason"}``) when ``memory.consolidate``
        absorbed a block after the decision."""
    def save(self, path: Path) -> None:
        """Saves the memory (the format of ``mneme memory``)."""
    @property
    def memory(self) -> "Memory":
        """A copy of the memory."""
    @property
    def selected_block(self) -> Optional[int]:
        """The block that drives the next action; None while the memory is empty (or while
        the ``cusum`` detector's new-dynamics hypothesis drives)."""
    @property
    def scores(self) -> list[Optional[float]]:
        """Each block's window log-likelihood (nats) after the last transition, by block id."""
    @property
    def last_act_seconds(self) -> float:
        """Seconds the Rust library spent in the last ``act`` (no binding overhead)."""
    @property
    def episode(self) -> int: ...
    @property
    def transitions(self) -> int: ...
    @property
    def config(self) -> dict: ...

DynamicsFn = Callable[[np.ndarray, np.ndarray], ArrayLike]
"""``f(states (N, state_dim) float32, actions (N, action_dim) float32) -> next states
(N, state_dim)``, called once per planned step for the whole population."""

class Mpc:
    """The agent's planner (iCEM with trajectory sampling, ``config``'s ``[mpc]`` keys) over
    dynamics you give: MPC over a true simulator (the oracle a learned model is measured
    against) or a model of your own. Non-finite next states rank their sequence last; an
    error the callable raises is raised by ``act``. Identical particles (a deterministic
    simulator) give the same plan as one."""

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        action_low: ArrayLike,
        action_high: ArrayLike,
        cost: Union[GoalCost, CostFn],
        dynamics: DynamicsFn,
        *,
        config: Config = None,
        seed: Optional[int] = None,
    ) -> None: ...
    def act(self, state: ArrayLike, goal: Optional[ArrayLike] = None) -> np.ndarray:
        """The first action of the plan from ``state``; warm-starts the next call's plan."""
    def reset(self) -> None:
        """Forgets the warm start: call at the start of every episode."""

class Memory:
    """One block (a world model and its episodes) per kind of dynamics met."""

    @staticmethod
    def load(path: Path) -> "Memory": ...
    def save(self, path: Path) -> None: ...
    @property
    def blocks(self) -> list[dict[str, Any]]:
        """``id``, ``transitions``, ``episodes`` and ``history`` of every block."""
    @property
    def config(self) -> dict: ...
    def __len__(self) -> int: ...

class WorldModel:
    """A feature network with an exact Bayesian linear last layer and heteroskedastic noise."""

    @staticmethod
    def fit(
        x: ArrayLike,
        y: ArrayLike,
        *,
        config: Config = None,
        seed: Optional[int] = None,
        episodes: Optional[Sequence[int]] = None,
    ) -> "WorldModel":
        """Fits ``X (n, D) -> Y (n, p)``; ``episodes``: lengths of consecutive episodes."""
    def predict(self, x: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(mean (n, p), aleatoric (n, p, p), epistemic (n, p, p))``."""
    def log_likelihood(self, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        """Per-row predictive log-density (nats)."""
    def save(self, path: Path) -> None: ...
    @staticmethod
    def load(path: Path) -> "WorldModel": ...
    @property
    def input_dim(self) -> int: ...
    @property
    def output_dim(self) -> int: ...

class RunRecorder:
    """Records a run driven from Python as ``mneme run`` records its runs."""

    def __init__(self, dt: float, *, state_names: Optional[Sequence[str]] = None) -> None: ...
    def step(
        self,
        agent: Agent,
        env: str,
        obs: ArrayLike,
        action: ArrayLike,
        target: ArrayLike,
        distance: float,
        *,
        plan_ms: float = 0.0,
        point: Optional[ArrayLike] = None,
    ) -> None: ...
    def end_episode(self, agent: Agent, reached_s: Optional[float], final_distance: float) -> None: ...
    def save(self, path: Path, agent: Agent, *, calibration_fit_episodes: int = 3) -> None:
        """Writes the run folder (never over an existing one); the calibration study only when
        the agent began with an empty memory."""
    @property
    def episodes(self) -> int: ...
