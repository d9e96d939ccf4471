"""Every row of the paper's tables as a recipe.

A :class:`Method` says what the agent sees (the delay layer's view), how it
encodes it (a Delay-Aware Encoder, SB3's flat default, or none for the MPC),
whether the physics-based safety controller filters its actions, and which
reward weights it trains on. Training, evaluation and the notebooks look
methods up here by name; nothing else defines "DAROM-GRU".

Whatever reward a method trains on, evaluation scores every episode with the
DAROM reward (the environment's default weights) as the tables report.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from darom.scenario.demand import DIFFICULTIES, check_difficulty  # noqa: F401 (the scenario's rule)
from darom.validation import check_choice

# Reward weights w_k (env config "reward_weights") that differ from the
# environment's defaults, by reward name. "darom" is the paper's reward: every
# component weighted 0.1 (the release's total scale).
REWARDS: dict[str, dict[str, float]] = {
    "darom": {},
    # DRL-ORMOC (IEEE 9922428) has no public code and its paper is not
    # available here. Our reading of "tuned the reward hyperparameters": the
    # same components, with twice DAROM's comfort and gap weights and half its
    # progress weight (a smoother, more cautious merging controller).
    "drl-ormoc": {"progress": 0.05, "comfort": 0.2, "gap": 0.2},
}


@dataclass(frozen=True)
class Method:
    """One method of the paper's tables.

    :param name: registry key, e.g. ``"darom-gru"``
    :param label: how the paper's tables print it, e.g. ``"DAROM-GRU"``
    :param view: delay-layer view of the augmented state x_t (see :mod:`darom.delay.layout`)
    :param encoder: ``"mlp"``, ``"gru"``, ``"transformer"``, ``"none"`` (SB3's flat
        default) for SAC agents; ``None`` for the MPC
    :param safety: whether the safety controller filters the actions
    :param reward: key of :data:`REWARDS` the agent trains on
    :param group: ``"main"`` (main-results table), ``"ablation"`` (the paper's ablation rows,
        without the safety controller) or ``"ablation-sc"`` (the same rows with it)
    :param description: one line for the README and notebooks
    """

    name: str
    label: str
    view: str
    encoder: str | None
    safety: bool
    reward: str = "darom"
    group: str = "main"
    description: str = ""

    @property
    def learned(self) -> bool:
        """Whether the method is a SAC agent that needs training."""
        return self.encoder is not None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_ALL = [
    Method("mpc", "MPC", "delay", None, safety=False,
           description="three-phase MPC on delay-compensated positions (L-BFGS-B)"),
    Method("drl-ormoc", "DRL-ORMOC", "delayed_only", "none", safety=True, reward="drl-ormoc",
           description="deep-RL merging controller on the latest received observation, no delay compensation"),
    Method("no-encoder", "No Encoder", "full", "none", safety=True,
           description="raw flat augmented state into SB3's default MLP"),
    Method("darom-mlp", "DAROM-MLP", "full", "mlp", safety=True,
           description="Delay-Aware Encoder, flat action buffer"),
    Method("darom-gru-nosc", "DAROM-GRU w/o SC", "full", "gru", safety=False,
           description="DAROM-GRU without the safety controller"),
    Method("darom-gru", "DAROM-GRU", "full", "gru", safety=True,
           description="Delay-Aware Encoder, GRU over the action buffer"),
    Method("darom-transformer", "DAROM-Transformer", "full", "transformer", safety=True,
           description="Delay-Aware Encoder, self-attention over entity tokens"),
    # The ablation variants run WITHOUT the safety controller, as the paper's did
    # (docs/scenario.md, "safety controller in the ablations"); the "-sc" twins below are the option.
    Method("delayed-only", "Delayed State Only", "delayed_only", "gru", safety=False, group="ablation",
           description="o_t only (the GRU encoder's observation stream and fusion)"),
    Method("delayed-delay", "Delayed State + Delay Magnitude", "delay", "gru", safety=False, group="ablation",
           description="o_t and ω_t, no action buffer"),
    Method("delayed-actions", "Delayed State + Action Buffer", "actions", "gru", safety=False, group="ablation",
           description="o_t and u_t, no delay magnitude"),
    Method("linear-predictor", "Linear State Predictor", "linear_predictor", "gru", safety=False,
           group="ablation",
           description="neighbours moved forward by dv·ω·Δt; neither u_t nor ω_t"),
]
_ALL += [Method(f"{m.name}-sc", f"{m.label} + SC", m.view, m.encoder, safety=True, reward=m.reward,
                group="ablation-sc", description=f"{m.description}; with the safety controller")
         for m in list(_ALL) if m.group == "ablation"]
METHODS: dict[str, Method] = {m.name: m for m in _ALL}
MAIN_METHODS: tuple[str, ...] = tuple(m.name for m in _ALL if m.group == "main")
ABLATION_METHODS: tuple[str, ...] = tuple(m.name for m in _ALL if m.group == "ablation") + ("darom-gru",)
# the option: the same ablation table with the safety controller on every variant
ABLATION_SC_METHODS: tuple[str, ...] = tuple(m.name for m in _ALL if m.group == "ablation-sc") + ("darom-gru",)


def get_method(name: str) -> Method:
    """Look a method up by name; ``ValueError`` names the allowed ones."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; allowed methods: {', '.join(METHODS)}") from None


def reward_weights(reward: str) -> dict[str, float]:
    """Weight overrides of a named reward (empty for the DAROM reward)."""
    check_choice("reward", reward, tuple(REWARDS))
    return dict(REWARDS[reward])
