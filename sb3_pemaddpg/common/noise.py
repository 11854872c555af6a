"""Exploration noise of PE-MADDPG: one Gaussian scale adapted to the episodes' outcomes."""

from __future__ import annotations

from collections import deque

import numpy as np


class AdaptiveGaussianNoise:
    """
    Gaussian exploration noise whose scale ``sigma`` adapts to the training episodes' outcomes
    (PE-MADDPG, section 3.3): after a failed episode sigma rises by ``sigma_step`` (explore more), after
    a successful one it falls by ``sigma_step``, always within ``[sigma_min, sigma_max]``.

    There is exactly one sigma, owned by the algorithm: unlike SB3's ``ActionNoise``, ``reset()`` (which
    SB3 calls at every episode end and every ``learn()``) never changes it, and the object is never
    copied per env. With ``adaptive=False`` it is plain fixed Gaussian noise (MADDPG's).

    :param sigma: the initial scale (in the normalized action space ``[-1, 1]``)
    :param sigma_min: the lower bound of sigma
    :param sigma_max: the upper bound of sigma
    :param sigma_step: how much one episode moves sigma
    :param adaptive: adapt sigma at episode ends (``False``: sigma stays fixed)
    :param success_window: ``None`` adapts on each episode's own outcome; an integer ``w`` adapts on the
        success rate of the last ``w`` episodes instead: down when it is at least ``target_success_rate``,
        up otherwise
    :param target_success_rate: the success rate that counts as "successful" with ``success_window``
    """

    def __init__(
        self,
        sigma: float = 0.2,
        sigma_min: float = 0.02,
        sigma_max: float = 0.5,
        sigma_step: float = 0.02,
        adaptive: bool = True,
        success_window: int | None = None,
        target_success_rate: float = 0.5,
    ):
        if not 0 <= sigma_min <= sigma_max:
            raise ValueError(f"Need 0 <= sigma_min <= sigma_max, got sigma_min={sigma_min}, sigma_max={sigma_max}.")
        if not sigma_min <= sigma <= sigma_max:
            raise ValueError(
                f"The initial noise sigma={sigma} lies outside [sigma_min, sigma_max] = [{sigma_min}, {sigma_max}]."
            )
        if sigma_step < 0:
            raise ValueError(f"sigma_step must be >= 0, got {sigma_step}.")
        if success_window is not None and success_window < 1:
            raise ValueError(f"success_window must be None or >= 1, got {success_window}.")
        if not 0 <= target_success_rate <= 1:
            raise ValueError(f"target_success_rate must lie in [0, 1], got {target_success_rate}.")
        self.sigma = float(sigma)
        self.sigma_min = float(sigma_min)
        self.sigma_max = float(sigma_max)
        self.sigma_step = float(sigma_step)
        self.adaptive = adaptive
        self.success_window = success_window
        self.target_success_rate = target_success_rate
        self._recent_successes: deque[bool] = deque(maxlen=success_window or 1)
        self.n_updates = 0

    def __call__(self, shape: tuple[int, ...]) -> np.ndarray:
        """
        Draw noise of the current scale.

        :param shape: the shape of the noise, e.g. ``(n_envs, n_agents, act_dim)``
        :return: Gaussian noise with standard deviation ``sigma``, dtype float32
        """
        return np.random.normal(0.0, self.sigma, size=shape).astype(np.float32)

    def update(self, success: bool) -> float:
        """
        Adapt sigma to one finished training episode.

        :param success: whether the episode reached its goal (the env's ``is_success``)
        :return: the new sigma
        """
        if not self.adaptive:
            return self.sigma
        self.n_updates += 1
        if self.success_window is None:
            succeeded = bool(success)
        else:
            self._recent_successes.append(bool(success))
            succeeded = bool(np.mean(self._recent_successes) >= self.target_success_rate)
        step = -self.sigma_step if succeeded else self.sigma_step
        self.sigma = float(np.clip(self.sigma + step, self.sigma_min, self.sigma_max))
        return self.sigma

    def reset(self) -> None:
        """SB3 calls this at episode ends; sigma is deliberately kept (it only moves in :meth:`update`)."""

    def __repr__(self) -> str:
        mode = "adaptive" if self.adaptive else "fixed"
        return (
            f"AdaptiveGaussianNoise(sigma={self.sigma:.4g}, {mode}, bounds=[{self.sigma_min}, {self.sigma_max}], "
            f"step={self.sigma_step})"
        )
