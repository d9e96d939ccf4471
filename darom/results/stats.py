"""Statistics over runs with rliable (Agarwal et al., NeurIPS 2021): interquartile
mean (IQM) with stratified-bootstrap 95 % intervals per method, and the
probability that DAROM-GRU improves on each other method.

- **Score per run.** A run is one evaluation of a table row (one
  ``eval_seed`` of its ``episodes.csv``); its score is its success rate (%):
  the share of its episodes in which the ego reaches the end of the downstream
  edge. Success is the paper's headline metric and what the claims are about;
  it is bounded, so no normalisation is needed. Under the ``training_seeds``
  protocol a run is one training seed (the intervals then cover training
  variance); under the paper's protocol it is one evaluation re-run of a single
  model, and the ``protocol`` column says so.
- **Tasks.** One task per figure (Hard): the score matrix of a method is
  ``(n_runs, 1)``, and rliable's stratified bootstrap resamples runs.
- **Seeds.** rliable draws its bootstrap indices from numpy's global generator
  (``np.random.choice``), so every estimate here seeds it (``seed``) and
  restores the caller's state afterwards: same scores and seed, same intervals.
- The bootstrap itself, the IQM and P(X > Y) (Mann-Whitney U / (n_x n_y)) are
  rliable's; nothing here re-implements them.
- Versions: rliable 1.2 passes ``random_state=`` to arch's bootstrap, which arch
  8 rejects, so arch is pinned at 7.2; arch 7.2 calls pandas' private
  ``deprecate_kwarg`` with its pandas-2 signature, which pandas 3 changed.
  :func:`rliable_modules` bridges that one call while arch imports.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import pandas as pd

from darom.agents.methods import get_method

SCORE = "success_rate"  # the score of a run (%), see the module docstring
TARGET = "darom-gru"  # X of P(X > Y)
REPS = 2000  # bootstrap replications
SCORE_COLUMNS = ("success_rate", "collision_rate", "no_merge_rate", "avg_return", "avg_velocity", "override_share")


def run_scores(kind: str, preset: str, out: str | os.PathLike = "runs", profiles: Sequence[str] = ("uniform",),
               overrides: dict[str, Any] | None = None, skip_missing: bool = False) -> pd.DataFrame:
    """Per-run metrics of a table's grid, read from its evaluations' ``episodes.csv``.

    :param kind: ``main``, ``ablation`` or ``delay_profiles`` (see :func:`darom.experiments.jobs.table_cells`)
    :param preset: the preset whose evaluations (under ``out``) are read
    :param skip_missing: leave out the rows not evaluated yet (else ``FileNotFoundError``), as
        :mod:`darom.results.interim` does for a grid that is part-way
    :return: one row per (method, difficulty, delay profile, run) with ``run`` (the
        evaluation seed), ``protocol``, :data:`SCORE_COLUMNS` and ``model_env_steps`` (the env step
        of the model that run played; empty for a controller)
    """
    from darom.experiments.metrics import per_seed_metrics
    from darom.experiments.jobs import evaluation_jobs
    from darom.experiments.presets import get_preset, table_seeds

    protocol = {"paper": "re-runs of one model", "training_seeds": "independent training seeds"}[
        table_seeds(get_preset(preset))[2]]
    frames = []
    for job in evaluation_jobs(kind, preset, out, profiles, overrides):
        path = Path(job["out"]) / "episodes.csv"
        if not path.exists() and skip_missing:
            continue
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: evaluate the {kind} grid of preset {preset!r} first")
        per_run = per_seed_metrics(pd.read_csv(path)).rename(columns={"eval_seed": "run"})
        learned = get_method(job["method"]).learned
        episodes = pd.read_csv(path, usecols=lambda c: c == "run")
        if learned and "run" in episodes:  # the seeds the row holds decide (a settle row may hold more)
            protocol = "independent training seeds" if episodes["run"].nunique() > 1 else "re-runs of one model"
        if "model_env_steps" not in per_run:  # a controller, or episodes played before it was recorded
            per_run["model_env_steps"] = np.nan
        frames.append(per_run[["run", *SCORE_COLUMNS, "model_env_steps"]].assign(
            method=job["method"], label=get_method(job["method"]).label, difficulty=job["difficulty"],
            delay_profile=job["profile"],
            protocol=protocol if learned else "deterministic controller, different episodes"))
    cols = ["method", "label", "difficulty", "delay_profile", "protocol", "run", *SCORE_COLUMNS, "model_env_steps"]
    return pd.concat(frames, ignore_index=True)[cols] if frames else pd.DataFrame(columns=cols)


def rliable_modules() -> tuple[Any, Any]:
    """``(rliable.library, rliable.metrics)``, importing arch 7.2 under pandas 3 (see the
    module docstring): while arch imports, pandas' ``deprecate_kwarg`` also accepts the
    pandas-2 call ``deprecate_kwarg(old, new)`` (as a ``FutureWarning``)."""
    import pandas.util._decorators as decorators

    original = decorators.deprecate_kwarg

    def compatible(*args: Any, **kwargs: Any) -> Any:
        return original(FutureWarning, *args, **kwargs) if args and isinstance(args[0], str) else \
            original(*args, **kwargs)

    decorators.deprecate_kwarg = compatible
    try:
        from rliable import library, metrics
    finally:
        decorators.deprecate_kwarg = original
    return library, metrics


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed numpy's global generator (which rliable's bootstrap draws from) for a block,
    then restore the caller's state."""
    state = np.random.get_state()
    np.random.seed(int(seed))
    try:
        yield
    finally:
        np.random.set_state(state)


def _matrix(scores: pd.DataFrame, method: str, difficulty: str, metric: str, profile: str) -> np.ndarray:
    rows = scores[(scores["method"] == method) & (scores["difficulty"] == difficulty)
                  & (scores["delay_profile"] == profile)]
    if rows.empty:
        raise ValueError(f"no runs of method {method!r} on {difficulty!r} ({profile}) in the scores")
    return rows.sort_values("run")[metric].to_numpy(dtype=float).reshape(-1, 1)


def _methods(scores: pd.DataFrame, difficulty: str, profile: str) -> list[str]:
    sel = scores[(scores["difficulty"] == difficulty) & (scores["delay_profile"] == profile)]
    return list(dict.fromkeys(sel["method"]))


def iqm_estimates(scores: pd.DataFrame, difficulty: str = "hard", metric: str = SCORE, profile: str = "uniform",
                  methods: Sequence[str] | None = None, reps: int = REPS, seed: int = 0) -> pd.DataFrame:
    """IQM of each method's run scores with its stratified-bootstrap 95 % interval.

    :param scores: per-run scores (:func:`run_scores`)
    :param methods: which methods (default: every method of ``difficulty`` in ``scores``, in order)
    :return: columns ``method, label, n_runs, iqm, iqm_low, iqm_high``
    """
    rly, metrics = rliable_modules()
    methods = list(methods or _methods(scores, difficulty, profile))
    data = {m: _matrix(scores, m, difficulty, metric, profile) for m in methods}
    with seeded(seed):
        point, interval = rly.get_interval_estimates(data, lambda x: np.array([metrics.aggregate_iqm(x)]),
                                                     reps=reps)
    return pd.DataFrame([{"method": m, "label": get_method(m).label, "n_runs": len(data[m]),
                          "iqm": float(point[m][0]), "iqm_low": float(interval[m][0][0]),
                          "iqm_high": float(interval[m][1][0])} for m in methods])


def improvement_probabilities(scores: pd.DataFrame, target: str = TARGET, difficulty: str = "hard",
                              metric: str = SCORE, profile: str = "uniform", baselines: Sequence[str] | None = None,
                              reps: int = REPS, seed: int = 0) -> pd.DataFrame:
    """P(X > Y): the probability that a run of ``target`` (X) scores higher than a run of
    each baseline Y (ties count one half), with rliable's stratified independent
    bootstrap 95 % interval (runs of X and of Y resampled separately).

    :return: columns ``method_x, label_x, method_y, label_y, n_runs_x, n_runs_y,
        probability, probability_low, probability_high``
    """
    rly, metrics = rliable_modules()
    baselines = [m for m in (baselines or _methods(scores, difficulty, profile)) if m != target]
    x = _matrix(scores, target, difficulty, metric, profile)
    pairs = {m: (x, _matrix(scores, m, difficulty, metric, profile)) for m in baselines}
    with seeded(seed):
        point, interval = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=reps)
    return pd.DataFrame([{"method_x": target, "label_x": get_method(target).label, "method_y": m,
                          "label_y": get_method(m).label, "n_runs_x": len(x), "n_runs_y": len(pairs[m][1]),
                          "probability": float(point[m]), "probability_low": float(np.ravel(interval[m][0])[0]),
                          "probability_high": float(np.ravel(interval[m][1])[0])} for m in baselines])


def write_reliable(scores: pd.DataFrame, folder: str | os.PathLike, difficulty: str = "hard",
                   reps: int = REPS, seed: int = 0) -> dict[str, Path]:
    """Write ``table_iqm_<difficulty>.*``, ``table_probability_of_improvement.*`` and
    ``fig_reliable_<difficulty>.png`` from per-run scores (the main grid's)."""
    from darom.results.plots import fig_reliable
    from darom.results.tables import write_frame
    from darom.utils import atomic_write

    folder = Path(folder)
    iqm = iqm_estimates(scores, difficulty, reps=reps, seed=seed)
    poi = improvement_probabilities(scores, difficulty=difficulty, reps=reps, seed=seed)
    protocol = "; ".join(sorted(set(scores.loc[scores["difficulty"] == difficulty, "protocol"])))
    at = scores[scores["difficulty"] == difficulty]
    shown = dict(zip(at["method"], at["label"])) if "label" in at else {}  # carried rows keep their mark
    iqm["label"] = [shown.get(m, lab) for m, lab in zip(iqm["method"], iqm["label"])]
    for side in ("x", "y"):
        poi[f"label_{side}"] = [shown.get(m, lab) for m, lab in zip(poi[f"method_{side}"], poi[f"label_{side}"])]
    paths = {f"iqm_{k}": p for k, p in write_frame(iqm.round(3), f"table_iqm_{difficulty}", folder,
                                                   caption=f"IQM of success rate (%), {difficulty}").items()}
    pretty = pd.DataFrame({"X": poi["label_x"], "Y": poi["label_y"],
                           "runs X / Y": [f"{a} / {b}" for a, b in zip(poi["n_runs_x"], poi["n_runs_y"])],
                           "P(X > Y)": poi["probability"].round(3),
                           "95 % CI": [f"[{lo:.3f}, {hi:.3f}]" for lo, hi in
                                       zip(poi["probability_low"], poi["probability_high"])]})
    paths.update({f"poi_{k}": p for k, p in write_frame(
        pretty, "table_probability_of_improvement", folder,
        caption=f"Probability of improvement of DAROM-GRU, success rate, {difficulty}").items()})
    paths["poi_csv"] = atomic_write(folder / "table_probability_of_improvement.csv",
                                    lambda tmp: poi.round(4).to_csv(tmp, index=False))
    paths["fig"] = fig_reliable(iqm, poi, [folder / f"fig_reliable_{difficulty}.png"],
                                title=f"{difficulty.title()}, success rate per run; runs are: {protocol}")[0]
    return paths


def write_scores(scores: pd.DataFrame, kind: str, folder: str | os.PathLike) -> Path:
    """Write a grid's per-run scores as ``run_scores_<kind>.csv`` (small; the evidence behind
    the rliable tables and figure)."""
    from darom.utils import atomic_write

    return atomic_write(Path(folder) / f"run_scores_{kind}.csv",
                        lambda tmp: scores.round(4).to_csv(tmp, index=False))
