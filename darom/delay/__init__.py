"""Random-delay MDP layer (paper Definition 1): delay profiles and the wrapper.

Pure numpy and environment-agnostic: :class:`RandomDelayWrapper` turns any
environment with a Box observation (the merge env, Pendulum, ...) into a
random-delay MDP whose agent sees x_t = (o_t, u_t, ω_t), laid out by
:class:`AugmentedLayout`. See ``docs/delay.md`` for the semantics.
"""
from __future__ import annotations

from darom.delay.channel import DelayChannel
from darom.delay.layout import VIEWS, AugmentedLayout
from darom.delay.profiles import PROFILES, CallableProfile, DelayProfile, TraceProfile
from darom.delay.specs import make_profile, sample_delays
from darom.delay.wrapper import RandomDelayWrapper

__all__ = ["RandomDelayWrapper", "AugmentedLayout", "VIEWS", "PROFILES", "sample_delays",
           "make_profile", "DelayProfile", "TraceProfile", "CallableProfile", "DelayChannel"]
