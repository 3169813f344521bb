"""Gymnasium wrappers: actuators whose polarity changes behind the agent's back.

``ActuatorPolarity`` multiplies every action by a fixed sign vector; ``PolaritySchedule``
switches that vector between episodes along a schedule of named regimes. Both follow the
Gymnasium conventions (``reset(seed=..., options=...)``, the 5-tuple ``step``).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np

__all__ = ["ActuatorPolarity", "PolaritySchedule"]


def _signs(signs: Sequence[float], action_space: gym.spaces.Space) -> np.ndarray:
    s = np.asarray(signs, dtype=np.float64)
    shape = getattr(action_space, "shape", None)
    if s.ndim != 1 or shape is None or s.shape != tuple(shape):
        raise ValueError(
            f"signs: expected shape {shape} (one sign per action component), got {s.shape}"
        )
    if not np.all((s == 1.0) | (s == -1.0)):
        raise ValueError(f"signs: every entry must be +1 or -1, got {s.tolist()}")
    return s


class ActuatorPolarity(gym.ActionWrapper):
    """Applies ``signs * action`` to the wrapped environment: a sign of -1 reverses that
    actuator. With a symmetric box action space the result stays inside it.

    Args:
        env: the environment (a 1-D ``Box`` action space).
        signs: one +1 or -1 per action component.
    """

    def __init__(self, env: gym.Env, signs: Sequence[float]):
        super().__init__(env)
        self._signs = _signs(signs, env.action_space)

    @property
    def signs(self) -> np.ndarray:
        """The current sign vector (a copy)."""
        return self._signs.copy()

    @signs.setter
    def signs(self, signs: Sequence[float]) -> None:
        self._signs = _signs(signs, self.env.action_space)

    def action(self, action: Any) -> np.ndarray:
        a = np.asarray(action)
        return (a * self._signs).astype(a.dtype, copy=False)


class PolaritySchedule(gym.Wrapper):
    """Switches the actuator polarity between episodes: episode ``k`` (counted by ``reset``)
    runs under ``regimes[schedule[k]]``. ``info["regime"]`` names the current regime on reset
    and every step (for scoring only; an agent should not read it).

    Args:
        env: the environment (a 1-D ``Box`` action space).
        regimes: regime name -> sign vector, e.g. ``{"none": [1, 1], "first": [-1, 1]}``.
        schedule: regime names, one per episode; after its end ``reset`` raises.
    """

    def __init__(
        self,
        env: gym.Env,
        regimes: Mapping[str, Sequence[float]],
        schedule: Sequence[str],
    ):
        if not regimes:
            raise ValueError("regimes: at least one regime is needed")
        unknown = sorted({name for name in schedule if name not in regimes})
        if unknown:
            raise ValueError(f"schedule: unknown regimes {unknown}; known: {sorted(regimes)}")
        if len(schedule) == 0:
            raise ValueError("schedule: at least one episode is needed")
        self._polarity = ActuatorPolarity(env, next(iter(regimes.values())))
        super().__init__(self._polarity)
        self._regimes = {name: _signs(s, env.action_space) for name, s in regimes.items()}
        self._schedule = list(schedule)
        self._episode = -1

    @property
    def episode(self) -> int:
        """Index of the current episode (-1 before the first reset)."""
        return self._episode

    @property
    def regime(self) -> str:
        """Name of the current episode's regime."""
        if self._episode < 0:
            raise RuntimeError("no episode yet: call reset first")
        return self._schedule[self._episode]

    @property
    def schedule(self) -> list[str]:
        """The regime of every episode (a copy)."""
        return list(self._schedule)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._episode + 1 >= len(self._schedule):
            raise RuntimeError(f"the schedule's {len(self._schedule)} episodes are over")
        self._episode += 1
        self._polarity.signs = self._regimes[self.regime]
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, {**info, "regime": self.regime}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "regime": self.regime}
