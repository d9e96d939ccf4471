"""The delayed link RSU -> ego: which past state s_k the agent holds at step t.

Semantics (paper Definition 1, REFERENCE "Random-delay MDP"): state s_k is sent
at step k and becomes available at step k + d_k. At step t the agent holds
o_t = the available state with the **largest index** k (most recent by state
index, not by arrival: a late old state never replaces a newer one), and
ω_t = t - k. Because d_k <= Ω_max, s_(t-Ω_max) has always arrived by t, so
ω_t <= Ω_max; the reset state s_0 is available at once (d_0 = 0).

Packet loss (beyond the paper): a lost state never arrives on its own. To keep
ω_t <= Ω_max (the buffer length K = Ω_max must cover the gap), a lost state is
delivered anyway at its deadline k + Ω_max if no newer state has arrived by then,
like a link that retransmits before a hard deadline. So loss only hides a state
that a newer one would otherwise follow within Ω_max steps; with loss
probability 1 the agent sees s_(t-Ω_max) at every t >= Ω_max.

Only the last Ω_max + 1 states are kept: older ones can never be o_t again.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class Packet:
    """One state s_k in transit.

    :param index: k, the step the state belongs to
    :param arrival: the step it becomes available (k + d_k); ``inf`` while lost
    :param obs: the state as the agent will receive it
    :param delay: d_k as drawn, in steps
    :param lost: whether the link dropped it
    """

    index: int
    arrival: float
    obs: np.ndarray
    delay: int
    lost: bool = False


class DelayChannel:
    """Holds the states in transit and answers which one the agent has at step t.

    :param max_delay: Ω_max in steps
    """

    def __init__(self, max_delay: int) -> None:
        self.max_delay = int(max_delay)
        self._window: deque[Packet] = deque(maxlen=self.max_delay + 1)
        self._received: Packet | None = None
        self.t = 0

    def reset(self, obs0: np.ndarray) -> Packet:
        """Start an episode with the reset state s_0, received at once (ω_0 = 0).

        :param obs0: s_0 as received
        """
        self._window.clear()
        self._received = Packet(index=0, arrival=0, obs=obs0, delay=0)
        self._window.append(self._received)
        self.t = 0
        return self._received

    def step(self, obs: np.ndarray, delay: int, lost: bool = False) -> Packet:
        """Advance to step t + 1, send s_(t+1) with delay d_(t+1), return what is held then.

        :param obs: s_(t+1) as it will be received
        :param delay: d_(t+1) in steps, 0 <= d <= Ω_max
        :param lost: the link drops this state (see module docstring)
        :return: the packet of o_(t+1); ``t - packet.index`` is ω_(t+1)
        """
        if self._received is None:
            raise RuntimeError("DelayChannel.step() called before reset()")
        self.t += 1
        t = self.t
        self._window.append(Packet(index=t, arrival=np.inf if lost else t + delay,
                                   obs=obs, delay=int(delay), lost=bool(lost)))
        best = self._received
        for packet in self._window:
            if packet.index > best.index and packet.arrival <= t:
                best = packet
        if t - best.index > self.max_delay:
            # nothing newer than s_(t-Ω_max-1) arrived: s_(t-Ω_max) (lost) meets its deadline
            best = self._window[0]
            best.arrival = t
        self._received = best
        return best

    @property
    def received(self) -> Packet:
        """The packet of the state o_t held now."""
        if self._received is None:
            raise RuntimeError("DelayChannel has no state before reset()")
        return self._received
