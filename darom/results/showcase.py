"""A trained agent, shown: two shipped policies play the same table episode side by side.

:func:`play_showcase` plays each policy folder (:func:`darom.load_policy`: a ``policy/`` folder, a run
folder or an archived run record) on one table episode E_j (its environment seed,
:func:`darom.experiments.episodes.table_episode_seeds`) with the evaluation's stack
(:func:`darom.agents.stack.make_env`, DAROM reward, the held-out warm states, the run's own env config,
delay profile and Ω_max), recording per step t (s) the ego speed (m/s), its lane, ω_t (steps) and the
safety controller's overrides (:func:`darom.scenario.rollout.rollout`), and frames.
:func:`fig_showcase` draws them as small multiples (one column per agent: a strip of frames, then
speed, lane and ω_t against time, the overridden steps shaded); :func:`gif_showcase` writes them side by
side as an animated GIF.

**The same delay draws.** The delay layer (:class:`darom.delay.RandomDelayWrapper`) draws d_t from its
own stream 0, seeded by ``reset(seed=E_j)`` (:func:`darom.delay.profiles.delay_streams`), exactly one
draw per step whatever the action; ω_t follows from the d_t alone (the channel's arrivals). So two
agents on the same episode seed see the same ω_t at every step t both of them reach: the series are
equal on their common steps (one ends earlier when it merges, collides or times out). The traffic is
the same at reset and reacts to each ego afterwards, as in the tables.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from darom.results.plots import plt, save_figure
from darom.spec import DT

OVERRIDE_GID = "safety_override"  # the gid of the shaded override spans (tests count them)


@dataclass
class Played:
    """One agent's play of the showcase episode.

    :param label: the column title (the method's label)
    :param method: the method's name
    :param steps: one row per step: ``t_s`` (s), ``speed`` (m/s), ``lane``, ``omega`` (ω_t, steps),
        ``safety_override`` (bool), and the rest of :func:`darom.scenario.rollout.rollout`'s columns
    :param frames: rendered frames, ``frames[k]`` after step ``frame_steps[k]``
    :param frame_steps: the step (1-based) of each frame
    :param outcome: ``"merged"``, ``"collision"``, ... or ``"cut short"``
    :param policy: the policy folder played
    """

    label: str
    method: str
    steps: pd.DataFrame
    frames: list[np.ndarray]
    frame_steps: list[int]
    outcome: str
    policy: Path


def shipped_policy(method: str, difficulty: str, archive: str | os.PathLike) -> Path | None:
    """The policy folder an archive ships for ``method`` at ``difficulty`` (its run records
    ``runs/<method>/<difficulty>/s<seed>-<hash>/policy``), the lowest training seed first; ``None``: none."""
    from darom.agents.policy_file import find_policy

    base = Path(archive) / "runs" / method / difficulty
    runs = sorted(base.glob("s*-*"), key=lambda p: (int(p.name[1:].split("-")[0]), p.name)) if base.is_dir() else []
    return next((find_policy(r) for r in runs if find_policy(r) is not None), None)


def local_policy(method: str, difficulty: str, preset: str, runs_dir: str | os.PathLike, seed: int = 0
                 ) -> Path | None:
    """The policy folder of the run ``preset`` trains here for ``method``, ``difficulty`` and training
    seed ``seed`` (under ``runs_dir``), or ``None`` when that run has none (not trained here)."""
    from darom.agents.policy_file import find_policy
    from darom.experiments.runs import resolve_config, run_dir_for

    return find_policy(run_dir_for(resolve_config(method, difficulty, seed, preset), runs_dir))


SHOWCASE_METHODS = ("darom-gru", "no-encoder")  # the paper's method and its no-encoder baseline


def showcase_policies(preset: str, runs_dir: str | os.PathLike, archive: str | os.PathLike | None = None,
                      difficulty: str = "hard", methods: Sequence[str] = SHOWCASE_METHODS
                      ) -> tuple[dict[str, Path], str]:
    """The policies a showcase plays, and where they come from (one line to print).

    The archive's shipped policies (:func:`shipped_policy`) when it ships one for every method; else the
    runs ``preset`` trained here under ``runs_dir`` (:func:`local_policy`, training seed 0) when they all
    have one; else none (``{}``, and the line says why: a notebook then skips its showcase).

    :param preset: the preset whose runs are looked for here
    :param runs_dir: the training runs' folder
    :param archive: the preset's archive (``figures/<preset>-episodes``; ``None``: none)
    :param difficulty: the difficulty played
    :param methods: the methods, one column each (labels from :data:`darom.agents.methods.METHODS`)
    """
    from darom.agents.methods import METHODS

    labels = {m: METHODS[m].label for m in methods}
    if archive is not None:
        found = {labels[m]: shipped_policy(m, difficulty, archive) for m in methods}
        if all(found.values()):
            return found, f"the policies the archive {archive} ships ({', '.join(map(str, found.values()))})"
    found = {labels[m]: local_policy(m, difficulty, preset, runs_dir) for m in methods}
    shipped = "no archive given" if archive is None else f"the archive {archive} ships no {difficulty} policy of " + \
        " / ".join(m for m in methods if shipped_policy(m, difficulty, archive) is None)
    if all(found.values()):
        return found, (f"{shipped}: playing the {preset} preset's runs trained here instead "
                       f"({', '.join(map(str, found.values()))})")
    missing = " / ".join(labels[m] for m, p in zip(methods, found.values()) if p is None)
    return {}, f"{shipped}, and no {preset} run of {missing} ({difficulty}) was trained here: nothing to show"


def table_episode(j: int) -> int:
    """The environment seed of the tables' episode E_j (:func:`darom.experiments.episodes.table_episode_seeds`)."""
    from darom.experiments.episodes import table_episode_seeds

    return table_episode_seeds(1, int(j) + 1, independent=True)[0][int(j)]


def _setting(specs: Sequence[dict[str, Any]], key: str, given: Any, default: Any) -> Any:
    """The run setting ``key`` both policies were trained with (or ``given``); they must agree."""
    if given is not None:
        return given
    values = [((s.get("run") or {}).get("config") or {}).get(key, default) for s in specs]
    if any(v != values[0] for v in values[1:]):
        raise ValueError(f"the policies were trained with different {key} ({values}): they would not play the "
                         f"same episode; pass {key}= to choose one")
    return values[0]


def play_showcase(policies: Mapping[str, str | os.PathLike], episode_seed: int, difficulty: str | None = None,
                  delay_profile: Any = None, env_config: dict[str, Any] | None = None, render_every: int = 5,
                  max_steps: int | None = None) -> dict[str, Played]:
    """Play each policy on the same episode (environment seed ``episode_seed``) under the same delay draws.

    :param policies: column label -> a policy folder, run folder or archived run record (``policy/``)
    :param episode_seed: the episode E_j's environment seed (e.g. ``table_episode_seeds(1, n, True)[0][j]``)
    :param difficulty: ``"easy"``, ``"medium"`` or ``"hard"`` (``None``: the runs' own, which must agree)
    :param delay_profile: the delay profile (``None``: the runs' training profile, the tables' uniform)
    :param env_config: the env config (``None``: the runs' ``env``, which must agree); evaluation's
        held-out warm states are used (:func:`darom.scenario.config.heldout_config`)
    :param render_every: keep a frame every this many steps (0: none)
    :param max_steps: stop after this many steps (``None``: the whole episode)
    :raises ValueError: no policies, a bad seed, or runs whose settings disagree
    :raises FileNotFoundError: a path without a policy
    """
    from darom.agents.methods import METHODS
    from darom.agents.policy_file import load_policy
    from darom.agents.stack import make_env
    from darom.scenario.config import heldout_config
    from darom.scenario.rollout import rollout
    from darom.validation import check_number

    if not policies:
        raise ValueError("play_showcase needs at least one policy")
    episode_seed = int(check_number("episode_seed", episode_seed, integer=True, low=0))
    render_every = int(check_number("render_every", render_every, integer=True, low=0))
    loaded = {label: load_policy(path) for label, path in policies.items()}
    specs = [p.spec for p in loaded.values()]
    difficulty = _setting(specs, "difficulty", difficulty, "hard")
    profile = _setting(specs, "delay_profile", delay_profile, "uniform")
    max_delay = _setting(specs, "max_delay", None, 20)
    env_config = heldout_config(_setting(specs, "env", env_config, {}))
    played = {}
    for label, policy in loaded.items():
        env = make_env(policy.method, difficulty, profile, max_delay, env_config, train_reward=False,
                       render_mode="rgb_array" if render_every else None)
        try:
            steps, frames, outcome = rollout(env, policy, episode_seed, render_every, max_steps)
        finally:
            env.close()
        steps.insert(0, "t_s", (np.arange(len(steps)) + 1) * DT)
        steps["omega"] = steps["delay"].astype(int)
        played[label] = Played(label or METHODS[policy.method].label, policy.method, steps, frames,
                               [render_every * (k + 1) for k in range(len(frames))], outcome, policy.folder)
    return played


def override_spans(flags: Sequence[bool]) -> list[tuple[int, int]]:
    """The runs of overridden steps as half-open index ranges ``[a, b)`` (step i covers
    t in ((i)·Δt, (i+1)·Δt])."""
    flags = np.asarray(flags, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def strip_steps(played: Mapping[str, Played], n_frames: int) -> list[int]:
    """``n_frames`` frame steps evenly spread over the longest episode's frames (shared by every column)."""
    steps = max((p.frame_steps for p in played.values()), key=len)
    if not steps:
        return []
    idx = np.unique(np.linspace(0, len(steps) - 1, min(n_frames, len(steps))).round().astype(int))
    return [steps[i] for i in idx]


def fig_showcase(played: Mapping[str, Played], paths: Sequence[str | os.PathLike], n_frames: int = 4
                 ) -> dict[str, int]:
    """Small multiples, one column per agent: ``n_frames`` frames at the same times, then ego speed
    (m/s), lane and ω_t (steps) against time (s), the safety controller's overrides shaded in each.

    :param played: :func:`play_showcase`'s result
    :param paths: the figure files (PNG: no timestamp, the same input gives the same bytes)
    :param n_frames: frames in each column's strip (0: none)
    :return: label -> the overridden steps the figure shades (counted from the drawn spans)
    """
    strip = strip_steps(played, n_frames) if n_frames else []
    rows = len(strip) + 3
    ratios = [0.55] * len(strip) + [1.0, 0.7, 0.8]
    fig, axes = plt.subplots(rows, len(played), figsize=(6.0 * len(played), 0.55 * len(strip) + 5.4),
                             gridspec_kw={"height_ratios": ratios}, squeeze=False)
    t_max = max(float(p.steps["t_s"].max()) if len(p.steps) else DT for p in played.values())
    marked = {}
    for c, (label, p) in enumerate(played.items()):
        for r, step in enumerate(strip):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            ax.grid(False)
            if step in p.frame_steps:
                ax.imshow(p.frames[p.frame_steps.index(step)], aspect="auto", interpolation="nearest")
                ax.set_ylabel(f"t = {step * DT:.1f} s", rotation=0, ha="right", va="center", fontsize=7)
            else:
                ax.text(0.5, 0.5, f"episode over at t = {len(p.steps) * DT:.1f} s ({p.outcome})",
                        ha="center", va="center", fontsize=7, transform=ax.transAxes)
            if r == 0:
                ax.set_title(f"{p.label}: {p.outcome}, {int(p.steps['safety_override'].sum())} SC overrides")
        t, spans = p.steps["t_s"].to_numpy(), override_spans(p.steps["safety_override"])
        series = [("speed", "ego speed (m/s)"), ("lane", "lane (−1: ramp)"), ("omega", "ω_t (steps)")]
        for r, (column, ylabel) in enumerate(series, start=len(strip)):
            ax = axes[r, c]
            ax.step(t, p.steps[column].to_numpy(), where="post" if column != "speed" else "pre",
                    color="C0" if column != "omega" else "C2", lw=1.2)
            for a, b in spans:
                ax.axvspan(a * DT, b * DT, color="C3", alpha=0.25, lw=0, gid=OVERRIDE_GID,
                           label="SC override" if (a, b) == spans[0] else None)
            ax.set_xlim(0.0, t_max)
            ax.set_ylabel(ylabel, fontsize=8)
            if column == "lane":
                ax.set_yticks(sorted({-1, 0, 1, 2, *p.steps["lane"].astype(int).unique().tolist()}))
            if column == "speed" and spans:
                ax.legend(loc="upper right", fontsize=7)
        axes[-1, c].set_xlabel("time since the episode's start t (s)")
        fig.align_ylabels(axes[len(strip):, c])
        patches = [a for a in axes[len(strip), c].patches if a.get_gid() == OVERRIDE_GID]
        marked[label] = int(round(sum(pt.get_width() if hasattr(pt, "get_width") else
                                      np.ptp(pt.get_xy()[:, 0]) for pt in patches) / DT))
    fig.tight_layout(h_pad=0.3)
    save_figure(fig, paths)
    return marked


def _label_bar(width: int, text: str, alarm: bool) -> np.ndarray:
    """A 14-px header with ``text`` (red when the safety controller overrides this step)."""
    from PIL import Image, ImageDraw

    bar = Image.new("RGB", (width, 14), (150, 20, 20) if alarm else (20, 20, 20))
    ImageDraw.Draw(bar).text((4, 1), text, fill=(255, 255, 255))
    return np.asarray(bar)


def gif_showcase(played: Mapping[str, Played], path: str | os.PathLike, fps: int = 10) -> Path:
    """The agents' frames one above the other, frame by frame, as an animated GIF (atomically); each
    under a header with its label, t, ω_t and "SC override" when the controller overrode that step. A
    column whose episode ended keeps its last frame.

    :raises ValueError: no frames (play with ``render_every > 0``)
    """
    from darom.scenario.rollout import save_gif

    steps = max((p.frame_steps for p in played.values()), key=len)
    frames = []
    for step in steps:
        parts = []
        for p in played.values():
            k = min(len(p.frames), max(1, sum(s <= step for s in p.frame_steps))) - 1
            if k < 0:
                continue
            at = min(p.frame_steps[k], len(p.steps)) - 1
            row = p.steps.iloc[at]
            over = bool(row["safety_override"])
            text = (f"{p.label}  t = {row['t_s']:.1f} s  w_t = {int(row['omega'])}  v = {row['speed']:.1f} m/s"
                    f"{'  SC override' if over else ''}{'' if step <= p.frame_steps[-1] else '  (' + p.outcome + ')'}")
            parts += [_label_bar(p.frames[k].shape[1], text, over), p.frames[k]]
        frames.append(np.concatenate(parts, axis=0))
    return save_gif(frames, path, fps)


def showcase_summary(played: Mapping[str, Played], marked: Mapping[str, int] | None = None) -> dict[str, Any]:
    """The key numbers of a showcase: whether ω_t is equal on the agents' common steps, and per agent
    its method, outcome, steps, safety overrides (and those the figure shades, ``marked``) and policy."""
    n = min(len(p.steps) for p in played.values())
    omegas = [p.steps["omega"].to_numpy()[:n] for p in played.values()]
    return {"common_steps": int(n), "omega_equal": bool(all(np.array_equal(o, omegas[0]) for o in omegas)),
            "agents": {label: {"method": p.method, "outcome": p.outcome, "steps": int(len(p.steps)),
                               "overrides": int(p.steps["safety_override"].sum()),
                               **({"marked": int(marked[label])} if marked is not None else {}),
                               "mean_speed": float(p.steps["speed"].mean()) if len(p.steps) else float("nan"),
                               "policy": str(p.policy)} for label, p in played.items()}}
