"""RandomDelayWrapper: any Box-observation env as a random-delay MDP (paper Definition 1).

The agent no longer sees s_t but the augmented state x_t = (o_t, u_t, ω_t):

* o_t: the most recent (by state index) state that has arrived by step t, see
  :mod:`darom.delay.channel`; ``undelayed`` parts (the ego row 0 of the merge
  env) are always the current ones;
* ω_t = t - (index of o_t) <= Ω_max;
* u_t: the last K = Ω_max sent actions, u_t[i] = a_(t-1-i) for i < ω_t and 0 for
  i >= ω_t (the paper's mask: only the actions applied since o_t was measured).

Indexing: ``reset()`` returns x_0 built from s_0, received at once (ω_0 = 0,
u_0 = 0, no delay drawn). The action given to the (t+1)-th ``step()`` is a_t;
it yields s_(t+1), which draws d_(t+1) (a trace's first value is d_1).

The observation is a flat float32 Box laid out by :class:`AugmentedLayout`
(:attr:`layout`); bounds: o from the inner space, u from the action space,
ω in [0, Ω_max]. Views drop parts (``AugmentedLayout.VIEWS``); the
``linear_predictor`` view replaces o_t by predictor(o_t, ω_t) and drops u_t, ω_t.

Beyond the paper, both off by default: packet loss (``loss_prob``, each state
after reset is lost independently; see the channel's deadline rule, which keeps
ω_t <= Ω_max) and Gaussian measurement noise (``noise_std``) on the delayed
parts, drawn once per state when it is sent (a state received twice carries the
same noise), not added to all-zero padding rows (obs with ndim >= 2), and
clipped to the inner observation bounds. Delays, losses and noise use three
independent streams seeded by ``reset(seed=...)``, so enabling loss or noise does
not change the delays drawn.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from darom.delay.channel import DelayChannel
from darom.delay.layout import AugmentedLayout, check_view
from darom.delay.profiles import DEFAULT_MAX_DELAY, check_max_delay, delay_streams
from darom.delay.specs import draw_delay, make_profile

Predictor = Callable[[np.ndarray, int], np.ndarray]


def undelayed_mask(undelayed: Any, obs_shape: tuple[int, ...]) -> np.ndarray:
    """Boolean mask of obs shape marking the parts never delayed.

    :param undelayed: None or () (nothing), row indices along axis 0, or a
        boolean mask of obs shape
    :param obs_shape: shape of s_t
    """
    mask = np.zeros(obs_shape, dtype=bool)
    if undelayed is None:
        return mask
    arr = np.asarray(undelayed)
    if arr.dtype == bool:
        if arr.shape != tuple(obs_shape):
            raise ValueError(f"undelayed boolean mask has shape {arr.shape}, "
                             f"expected the observation shape {tuple(obs_shape)}")
        return arr.copy()
    arr = arr.reshape(-1)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"undelayed must be row indices (ints) or a boolean mask, got {undelayed!r}")
    n_rows = obs_shape[0]
    for row in arr:
        if not -n_rows <= int(row) < n_rows:
            raise ValueError(f"undelayed row {int(row)} is outside the {n_rows} rows "
                             f"of the observation (allowed 0..{n_rows - 1})")
        mask[int(row)] = True
    return mask


class RandomDelayWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Turn ``env`` into a random-delay MDP whose agent sees x_t = (o_t, u_t, ω_t).

    :param env: environment with a Box observation and a Box action space
    :param profile: delay profile of d_t: a name in ``PROFILES``, a trace (list of
        delays in steps), a ``.csv`` of latencies in ms, a ``DelayProfile`` or a
        callable ``rng -> int`` (see :func:`darom.delay.make_profile`)
    :param max_delay: Ω_max in steps (= buffer length K), integer >= 0
    :param view: one of ``AugmentedLayout.VIEWS``
    :param undelayed: parts never delayed: row indices along axis 0 or a boolean
        mask of obs shape; None = ``env.unwrapped.undelayed_rows`` if the env
        has that attribute, else nothing
    :param predictor: ``predictor(o, omega) -> o_hat`` for the ``linear_predictor``
        view; None = ``env.unwrapped.linear_predictor`` if present
    :param loss_prob: probability that a state is lost, in [0, 1]
    :param noise_std: std of Gaussian noise on the delayed parts (obs units);
        a float or an array broadcastable to the obs shape, >= 0
    :param dt: Δt in s, used to convert a CSV of latencies in ms to steps
    """

    def __init__(self, env: gym.Env, profile: Any = "uniform",
                 max_delay: int = DEFAULT_MAX_DELAY, view: str = "full",
                 undelayed: Sequence[int] | np.ndarray | None = None,
                 predictor: Predictor | None = None, loss_prob: float = 0.0,
                 noise_std: float | np.ndarray = 0.0, dt: float = 0.1) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, profile=profile, max_delay=max_delay, view=view, undelayed=undelayed,
            predictor=predictor, loss_prob=loss_prob, noise_std=noise_std, dt=dt)
        gym.Wrapper.__init__(self, env)
        self.max_delay = check_max_delay(max_delay)
        self.view = check_view(view)
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"RandomDelayWrapper needs a Box observation space, got {obs_space!r}")
        if not isinstance(act_space, spaces.Box):
            raise ValueError(f"RandomDelayWrapper needs a Box action space (for the buffer u_t), "
                             f"got {act_space!r}")
        self.profile = make_profile(profile, self.max_delay, dt)
        self._obs_shape = tuple(obs_space.shape)
        self._action_dim = int(np.prod(act_space.shape))
        self.layout = AugmentedLayout(self._obs_shape, self._action_dim, self.max_delay, self.view)
        if undelayed is None:
            undelayed = getattr(env.unwrapped, "undelayed_rows", None)
        self._undelayed = undelayed_mask(undelayed, self._obs_shape)

        if self.view == "linear_predictor":
            if predictor is None:
                predictor = getattr(env.unwrapped, "linear_predictor", None)
            if predictor is None or not callable(predictor):
                raise ValueError("view 'linear_predictor' needs a predictor(o, omega) -> o_hat: pass "
                                 "predictor=... or give the environment a linear_predictor method")
        self.predictor = predictor

        if isinstance(loss_prob, bool) or not isinstance(loss_prob, (int, float, np.floating)) \
                or not 0.0 <= float(loss_prob) <= 1.0:
            raise ValueError(f"loss_prob must be a probability in [0, 1], got {loss_prob!r}")
        self.loss_prob = float(loss_prob)
        std = np.asarray(noise_std, dtype=np.float64)
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
        try:
            self._noise_std = np.broadcast_to(std, self._obs_shape).copy()
        except ValueError:
            raise ValueError(f"noise_std of shape {std.shape} does not broadcast to the "
                             f"observation shape {self._obs_shape}") from None
        self.noise_std = noise_std
        self._noisy = bool(np.any(self._noise_std > 0))

        self._o_low = np.asarray(obs_space.low, dtype=np.float32)
        self._o_high = np.asarray(obs_space.high, dtype=np.float32)
        self._a_low = np.asarray(act_space.low, dtype=np.float32).reshape(-1)
        self._a_high = np.asarray(act_space.high, dtype=np.float32).reshape(-1)
        k = self.layout.buffer_len
        self.observation_space = spaces.Box(
            low=self.layout.join(self._o_low, np.tile(self._a_low, (k, 1)), 0.0),
            high=self.layout.join(self._o_high, np.tile(self._a_high, (k, 1)), float(self.max_delay)),
            dtype=np.float32)

        self._channel = DelayChannel(self.max_delay)
        self._actions = np.zeros((k, self._action_dim), dtype=np.float32)  # raw a_(t-1-i)
        self._streams: list[np.random.Generator] | None = None
        self._t = -1
        self._current: np.ndarray | None = None
        self._last: tuple[np.ndarray, int] | None = None

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset env and link; s_0 is received at once: x_0 = (s_0, 0, 0).

        :param seed: seeds the inner env and the delay/loss/noise streams
        :param options: passed to the inner env
        """
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None or self._streams is None:
            self._streams = delay_streams(seed, 3)
        self.profile.reset(self._streams[0])
        self._t = 0
        self._actions[:] = 0.0
        self._current = np.array(obs, copy=True)
        packet = self._channel.reset(self._measure(self._current))
        return self._augment(packet.obs, 0), self._info(info, 0, 0, False)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply a_t at once (no action delay); s_(t+1) enters the link with delay d_(t+1).

        :param action: a_t, passed unchanged to the inner env; the buffer keeps it
            clipped to the action bounds
        """
        if self._streams is None or self._t < 0:
            raise RuntimeError("RandomDelayWrapper.step() called before reset()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        delay = draw_delay(self.profile, self._streams[0], self.max_delay)
        lost = bool(self.loss_prob > 0 and self._streams[1].random() < self.loss_prob)
        self._current = np.array(obs, copy=True)
        packet = self._channel.step(self._measure(self._current), delay, lost)
        if self._actions.shape[0]:
            self._actions[1:] = self._actions[:-1]
            self._actions[0] = np.clip(np.asarray(action, dtype=np.float32).reshape(-1),
                                       self._a_low, self._a_high)
        omega = self._t - packet.index
        x = self._augment(packet.obs, omega)
        return x, reward, terminated, truncated, self._info(info, omega, delay, lost)

    # ---------------------------------------------------------------- internals
    def _measure(self, obs: np.ndarray) -> np.ndarray:
        """s_t as sent over the link: with noise on the delayed non-padding parts."""
        sent = np.array(obs, dtype=np.float32, copy=True)
        if self._noisy:
            noise = self._streams[2].normal(0.0, 1.0, self._obs_shape) * self._noise_std
            keep = ~self._undelayed
            if sent.ndim >= 2:  # all-zero rows are padding (no vehicle): keep them zero
                keep &= np.any(sent != 0, axis=tuple(range(1, sent.ndim)), keepdims=True)
            sent = np.clip(sent + np.where(keep, noise, 0.0), self._o_low, self._o_high)
            sent = sent.astype(np.float32)
        return sent

    def _augment(self, received: np.ndarray, omega: int) -> np.ndarray:
        """Build x_t of this view from the received state and ω_t."""
        o = np.array(received, dtype=np.float32, copy=True)
        o[self._undelayed] = np.asarray(self._current, dtype=np.float32)[self._undelayed]
        self._last = (o, int(omega))
        if self.view == "linear_predictor":
            o_hat = np.asarray(self.predictor(o.copy(), int(omega)), dtype=np.float32)
            if o_hat.shape != self._obs_shape:
                raise ValueError(f"predictor returned shape {o_hat.shape}, expected {self._obs_shape}")
            return self.layout.join(np.clip(o_hat, self._o_low, self._o_high))
        u = self._actions * (np.arange(self._actions.shape[0]) < omega)[:, None]
        return self.layout.join(o, u, float(omega))

    def _info(self, info: dict[str, Any], omega: int, delay: int, lost: bool) -> dict[str, Any]:
        info = dict(info)
        info.update(delay=int(omega), received_step=self._t - int(omega),
                    state_delay=int(delay), state_lost=bool(lost))
        return info

    # ------------------------------------------------------------------- public
    @property
    def last_received(self) -> tuple[np.ndarray, int]:
        """(o_t, ω_t): the received state in the inner obs shape and its delay ω_t.

        o_t is what arrived: undelayed parts current, delayed parts from s_(t-ω_t)
        including measurement noise when ``noise_std > 0`` (clipped to bounds),
        never the predictor's output. A copy; read by the safety controller via
        ``env.get_wrapper_attr("last_received")``.
        """
        if self._last is None:
            raise RuntimeError("last_received is undefined before reset()")
        return self._last[0].copy(), self._last[1]

    @property
    def step_index(self) -> int:
        """t, the number of steps since the last reset."""
        return self._t
