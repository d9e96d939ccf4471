"""Budgets: ``smoke`` (seconds, for tests), ``quick`` (a laptop, the default of
``run_all.sh``), ``laptop`` (every table with 3 training seeds, one night on 2
cores) and ``paper`` (7M steps per agent, for GPUs and clusters).

A preset fixes the SAC hyper-parameters, the training budget, the in-training
evaluation and the evaluation protocol of the tables. Any key can be
overridden (``darom.train(..., overrides={...})``, ``--set key=value``).

The paper trains every agent for 7,000,000 steps at learning rate 3e-5 and
batch 512 and evaluates 500 episodes three times. On a 2-core CPU that is out
of reach (REFERENCE: ~64 env steps/s with the flat MLP, ~10 with a GRU), so
``quick`` scales the budget down and raises the learning rate to 3e-4, which
the prototype of this road learned with in ~60k steps undelayed. Both are
listed in the deviations of docs/scenario.md.

Budget per row. ``timesteps`` is a number (every row) or a dict per
difficulty (``{"easy": ..., "medium": ..., "hard": ...}``);
``timesteps_by_method`` maps a method to a number or to a dict per difficulty
and wins over ``timesteps`` where it says something (:func:`steps_for`). So a
preset can spend its budget where the paper's claims are (Hard, the rows
that carry a claim) and keep Easy and Medium cheaper. A run's config holds the
resolved number only, so a row's run is reused as long as its own budget stays.

Table protocol (``table_protocol``, :func:`table_seeds`): ``"training_seeds"``
(default) evaluates every training seed once, so each row's interval is over
training seeds; ``"paper"`` re-runs the first seed's model ``table_repeats``
times (the paper's "repeated 3 times", which says nothing about training
variance). With a single training seed both are the paper's protocol.

Budgets of ``quick`` and ``laptop`` are read off the paper road's learning curves
(``docs/learning_curves.md``: every learned Hard row, held-out success every 5,000 steps; the steady
road's older reading is in ``docs/steady_road_study.md``). Every claim is checked on Hard, so Hard gets
the steps, the same for every row so that the rows compare; Easy and Medium (the main table's other
columns, no claim) get 5,000.

- ``quick``: 10,000 on Hard, what its 2-hour limit on 2 cores allows (seven of the ten Hard rows run a
  GRU at 9-13 env steps/s; 25,000 did not fit, docs/history.md). On the curves (seed 0) 10,000 is where
  the rows with the safety controller merge: No Encoder 100 %, DAROM-MLP and DRL-ORMOC 90 %, DAROM-GRU
  80 % held-out success, while the ablations and DAROM-GRU w/o SC are still at 0 %. So quick's Hard
  table shows trained agents for the main rows and untrained ones for the ablations: claim 4 cannot be
  read from it.
- ``laptop``: 20,000 on Hard, 3 training seeds. DAROM-GRU's seed 0 is at 100 % from 15,000 on (15k and
  20k), near the free-road speed the paper's best agent drives (29.53–29.57 m/s; 29.1 ± 0.5 m/s here, on
  the table's episodes), and Delayed State Only starts to merge there (50 / 30 % at 15k / 20k).
  Measured on the 2-core machine (``figures/compute_training.csv``, 44 of its 66 runs timed from step 0,
  two at a time): a Hard run of 20,000 steps 14.5 min on average (23.0 env steps/s), an Easy / Medium
  run of 5,000 steps 3.0 / 3.8 min, so the 30 Hard and 36 Easy/Medium runs take about 4.6 h on 2 cores
  and the table evaluations 0.76 h of one core (``figures/compute_evaluation.csv``); 30,000 Hard steps
  would add about 3.6 h. A finished run is reused by a config that differs only in the preset's name
  (:func:`darom.experiments.runs.equivalent_run`), so the study's 20,000-step runs are laptop's Hard
  runs and quick's seed-0 Easy/Medium runs are laptop's.

Two keys concern speed, not results: ``sac.trainer`` ("fast", the default:
:class:`darom.agents.fast_sac.FastSAC`, SB3's math in a faster ``train()``; "sb3":
SB3's own ``SAC.train``) and ``n_envs`` (env worker processes collecting
experience, default 1; ``gradient_steps`` is multiplied by it so the updates
per env step stay the same). Both are part of a run's config, hash and key: "fast" and "sb3" agree
within float tolerance, not bit for bit, and more env workers collect other experience.

A grid resolves its preset once (:func:`resolve_preset`: overrides applied, every key checked) and
every run and evaluation receives that resolution; a run's resolved config then holds every default
(:func:`darom.experiments.runs.resolve_config`) and is keyed (:mod:`darom.experiments.keys`).
"""
from __future__ import annotations

import copy
from typing import Any, Callable

from darom.validation import check_bool, check_choice, check_number

PRESETS: dict[str, dict[str, Any]] = {
    "smoke": {
        "timesteps": 300,             # env steps per agent: a number, or {difficulty: number}
        "timesteps_by_method": {},    # method -> number or {difficulty: number}; wins over timesteps
        "sac": {"learning_rate": 3e-4, "batch_size": 32, "buffer_size": 5_000,
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},   # "fast" (darom.agents.fast_sac.FastSAC, same math) or "sb3"
        "n_envs": 1,                  # env worker processes feeding the learner (1: in-process)
        "checkpoint_freq": 200,       # env steps between checkpoints (model + replay buffer)
        "eval_freq": 0,               # env steps between in-training evaluations (0: off)
        "eval_episodes": 0,           # episodes per in-training evaluation
        "train_seeds": [0],           # independent training seeds per (method, difficulty)
        "table_episodes": 2,          # evaluation episodes per seed for the tables
        "table_repeats": 1,           # evaluation repeats of one model (paper: 3), paper protocol
        "table_protocol": "training_seeds",  # or "paper": re-runs of the first seed's model
        "claims_interims": (2, 3),    # training seeds per row at each look of the claims: TEST-ONLY (smoke)
        "env": {"road": "paper",      # the release's road (darom.scenario.config.ROADS); named in every
                                      # preset, so a run's config hash says which road it drove
                "ego_time_limit_s": 30.0,  # s, shorter episodes keep smoke runs fast
                "warm_state_buckets": 4},  # few warm states to build on road "steady" (each one warm-up)
        "train_env": {},              # env keys for the training env only (evaluations use "env")
    },
    "quick": {
        # Hard carries every claim: it gets the steps a 2-hour run allows (see the docstring)
        "timesteps": {"easy": 5_000, "medium": 5_000, "hard": 10_000},
        "timesteps_by_method": {},
        "sac": {"learning_rate": 3e-4, "batch_size": 128, "buffer_size": 100_000,
                "learning_starts": 1_000, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},
        "n_envs": 1,
        "checkpoint_freq": 5_000,
        "eval_freq": 5_000,           # held-out learning curve of every run (Easy/Medium: once, at the end)
        "eval_episodes": 10,
        "train_seeds": [0],
        "table_episodes": 10,
        "table_repeats": 3,
        "table_protocol": "training_seeds",
        "claims_interims": (5, 10),   # the pre-registered looks (docs/preregistration.md, darom.results.claims)
        "env": {"road": "paper"},
        "train_env": {},
    },
    "paper": {
        "timesteps": 7_000_000,
        "timesteps_by_method": {},
        "sac": {"learning_rate": 3e-5, "batch_size": 512, "buffer_size": 1_000_000,
                "learning_starts": 100, "train_freq": 1, "gradient_steps": 1,
                "trainer": "fast"},
        "n_envs": 1,
        "checkpoint_freq": 100_000,
        "eval_freq": 100_000,
        "eval_episodes": 51,
        "train_seeds": [0],
        "table_episodes": 500,
        "table_repeats": 3,
        "table_protocol": "paper",
        "claims_interims": (5, 10),
        "env": {"road": "paper"},
        "train_env": {},
    },
}
# Every table with 3 training seeds and >= 100 evaluation episodes per row (3 x 34), 20,000 steps on every
# difficulty so that a column compares difficulties, not budgets (issue 37), resumable (runs and
# evaluations are cached, checkpoints every 5k steps); `python -m darom settle --preset laptop --dry-run`
# estimates what is left. Its SAC settings and in-training evaluations are quick's (docs/reproducing.md).
PRESETS["laptop"] = {**copy.deepcopy(PRESETS["quick"]),
                     "timesteps": {"easy": 20_000, "medium": 20_000, "hard": 20_000},
                     "train_seeds": [0, 1, 2], "table_episodes": 34, "table_protocol": "training_seeds"}
PROTOCOLS = ("training_seeds", "paper")


def _train_freq(name: str, value: Any) -> None:
    if isinstance(value, (list, tuple)):
        if len(value) != 2 or value[1] not in ("step", "episode"):
            raise ValueError(f"{name} must be a positive integer or [n, 'step' | 'episode'], got {value!r}")
        value = value[0]
    check_number(name, value, integer=True, low=1)


def _gradient_steps(name: str, value: Any) -> None:
    if check_number(name, value, integer=True, low=-1) == 0:
        raise ValueError(f"{name} must be a positive integer or -1 (as many as env steps), got 0")


def _auto_or_number(low: float | None, low_open: bool) -> Callable[[str, Any], None]:
    def check(name: str, value: Any) -> None:
        if isinstance(value, str) and (value == "auto" or value.startswith("auto_")):
            if value.startswith("auto_"):
                check_number(f"{name} initial value", _float_or_none(value[5:]), low=0, low_open=True)
            return
        check_number(name, value, low=low, low_open=low_open)
    return check


def _float_or_none(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def _number(**limits: Any) -> Callable[[str, Any], None]:
    return lambda name, value: check_number(name, value, **limits)


# The keys of "sac" a run may set (Stable-Baselines3 SAC keyword arguments) and the rule of each.
# A new key (e.g. a trainer option) needs an entry here, or check_run_config rejects it.
SAC_KEYS: dict[str, Callable[[str, Any], Any]] = {
    "learning_rate": _number(low=0, low_open=True),
    "buffer_size": _number(integer=True, low=1),
    "learning_starts": _number(integer=True, low=0),
    "batch_size": _number(integer=True, low=1),
    "tau": _number(low=0, high=1, low_open=True),
    "gamma": _number(low=0, high=1),
    "train_freq": _train_freq,
    "gradient_steps": _gradient_steps,
    "n_steps": _number(integer=True, low=1),
    "ent_coef": _auto_or_number(0, True),
    "target_update_interval": _number(integer=True, low=1),
    "target_entropy": _auto_or_number(None, False),
    "use_sde": check_bool,
    "sde_sample_freq": _number(integer=True, low=-1),
    "use_sde_at_warmup": check_bool,
    "optimize_memory_usage": check_bool,
    "stats_window_size": _number(integer=True, low=1),
    # not an SB3 argument: which train() runs (darom.agents.fast_sac.TRAINERS), popped before SAC(...)
    "trainer": lambda name, value: check_choice(name, value, ("sb3", "fast")),
}
# Every other preset key and its rule ("sac" and "env" have their own).
RUN_KEYS: dict[str, Callable[[str, Any], Any]] = {
    "timesteps": lambda name, value: _budget(name, value),
    "checkpoint_freq": _number(integer=True, low=0),
    "eval_freq": _number(integer=True, low=0),
    "eval_episodes": _number(integer=True, low=0),
    "table_episodes": _number(integer=True, low=1),
    "table_repeats": _number(integer=True, low=1),
    "table_protocol": lambda name, value: check_choice(name, value, PROTOCOLS),
    "n_envs": _number(integer=True, low=1),  # env worker processes feeding the learner
}


def _budget(name: str, value: Any) -> None:
    """A budget: a positive integer, or a dict of them per difficulty (see :func:`steps_for`)."""
    if isinstance(value, dict):
        for difficulty, steps in value.items():
            check_choice(f"difficulty in {name}", difficulty, ("easy", "medium", "hard"))
            check_number(f"{name}[{difficulty!r}]", steps, integer=True, low=1)
    else:
        check_number(name, value, integer=True, low=1)


def check_run_config(config: dict[str, Any]) -> dict[str, Any]:
    """Check the type and range of every key of a preset-shaped config (``sac.*`` and ``env.*`` included).

    :param config: a preset with overrides applied (``train_seeds``/``table_*`` may be absent)
    :return: ``config``, unchanged
    :raises ValueError: the first bad key, naming its value and what is allowed
    """
    from darom.scenario.config import merge_config

    for key, value in config.items():
        if key in RUN_KEYS:
            RUN_KEYS[key](key, value)
        elif key == "train_seeds":
            if not isinstance(value, (list, tuple)) or not value:
                raise ValueError(f"train_seeds must be a non-empty list of seeds, got {value!r}")
            for seed in value:
                check_number("train_seeds entry", seed, integer=True, low=0)
        elif key == "sac":
            if not isinstance(value, dict):
                raise ValueError(f"sac must be a dict of SAC options, got {value!r}")
            for name, v in value.items():
                if name not in SAC_KEYS:
                    raise ValueError(f"unknown config key 'sac.{name}'; allowed: "
                                     f"{', '.join('sac.' + k for k in SAC_KEYS)}")
                SAC_KEYS[name](f"sac.{name}", v)
        elif key == "timesteps_by_method":
            from darom.agents.methods import get_method

            if not isinstance(value, dict):
                raise ValueError(f"timesteps_by_method must be a dict method -> steps, got {value!r}")
            for method, budget in value.items():
                get_method(method)
                _budget(f"timesteps_by_method[{method!r}]", budget)
        elif key in ("env", "train_env"):
            merge_config(value)
    return config


def get_preset(name: str) -> dict[str, Any]:
    """A deep copy of a preset; ``ValueError`` names the allowed ones."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; allowed presets: {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def resolve_preset(preset: str | dict[str, Any], overrides: dict[str, Any] | None = None,
                   seeds: Any = None) -> dict[str, Any]:
    """A preset with its overrides applied and checked, ONCE: what every run and evaluation of one
    grid receives (``plan`` -> ``jobs`` -> ``runs`` -> training / evaluation take it as it is).

    :param preset: a name of :data:`PRESETS`, or a dict this function returned (returned as it is)
    :param overrides: preset keys to change (:func:`apply_overrides`)
    :param seeds: training seeds instead of the preset's ``train_seeds``
    :return: the preset's keys plus ``"preset"`` (its name)
    :raises ValueError: an unknown preset or key, or a bad value
    """
    if isinstance(preset, dict):
        if "preset" not in preset or overrides or seeds is not None:
            raise ValueError("a resolved preset (resolve_preset's dict) takes no more overrides or seeds")
        return preset
    if not isinstance(preset, str):
        raise ValueError(f"preset must be a preset name, got {preset!r}")
    cfg = apply_overrides(get_preset(preset), overrides)
    if seeds is not None:
        cfg["train_seeds"] = list(seeds)
    check_run_config(cfg)
    return {**cfg, "preset": preset}


def _steps(value: Any, difficulty: str, where: str) -> int | None:
    if isinstance(value, dict):
        unknown = set(value) - {"easy", "medium", "hard"}
        if unknown:
            raise ValueError(f"{where} has unknown difficulty {sorted(unknown)[0]!r}; allowed: easy, medium, hard")
        value = value.get(difficulty)
        if value is None:
            return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value <= 0:
        raise ValueError(f"{where} must be a positive integer or a dict of them per difficulty, got {value!r}")
    return int(value)


def steps_for(config: dict[str, Any], method: str, difficulty: str) -> int:
    """Env steps of one row: ``timesteps_by_method[method]`` (a number, or its entry
    for ``difficulty``) if given, else ``timesteps`` (a number, or its entry for
    ``difficulty``, which must then exist). ``ValueError`` on a malformed budget."""
    by_method = config.get("timesteps_by_method") or {}
    if not isinstance(by_method, dict):
        raise ValueError(f"timesteps_by_method must be a dict method -> steps, got {by_method!r}")
    if method in by_method:
        steps = _steps(by_method[method], difficulty, f"timesteps_by_method[{method!r}]")
        if steps is not None:
            return steps
    steps = _steps(config["timesteps"], difficulty, "timesteps")
    if steps is None:
        raise ValueError(f"timesteps has no entry for difficulty {difficulty!r}; give easy, medium and hard")
    return steps


def table_seeds(config: dict[str, Any]) -> tuple[list[int], list[int], str]:
    """(training seeds the tables need, evaluation seeds, protocol) of a preset config.

    ``training_seeds`` with several seeds: every training seed is evaluated once
    (evaluation seed = training seed). ``paper``, or a single training seed: the
    first seed's model is re-run ``table_repeats`` times (evaluation seeds 0..n-1).
    """
    protocol = config.get("table_protocol", "training_seeds")
    check_choice("table_protocol", protocol, tuple(PROTOCOLS))
    seeds = [int(s) for s in config["train_seeds"]]
    if protocol == "paper" or len(seeds) == 1:
        return seeds[:1], list(range(int(config["table_repeats"]))), "paper"
    return seeds, seeds, "training_seeds"


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``overrides`` into ``config`` (nested dicts merge; dotted keys like
    ``"sac.batch_size"`` reach inside). Unknown top-level keys raise ``ValueError``;
    :func:`check_run_config` checks the values."""
    if overrides is not None and not isinstance(overrides, dict):
        raise ValueError(f"overrides must be a dict of preset keys, got {type(overrides).__name__} {overrides!r}")
    out = copy.deepcopy(config)
    for key, value in (overrides or {}).items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"override keys must be names like 'sac.batch_size', got {key!r}")
        parts = key.split(".")
        target = out
        for part in parts[:-1]:
            if part not in target or not isinstance(target[part], dict):
                raise ValueError(f"unknown config key {key!r}; top-level keys: {', '.join(sorted(config))}")
            target = target[part]
        leaf = parts[-1]
        if len(parts) == 1 and leaf not in target:
            raise ValueError(f"unknown config key {key!r}; allowed: {', '.join(sorted(config))}")
        if isinstance(target.get(leaf), dict) and isinstance(value, dict):
            target[leaf] = {**target[leaf], **value}
        else:
            target[leaf] = value
    return out


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """Parse CLI ``--set key=value`` items; values are read as JSON when they parse."""
    import json

    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out
