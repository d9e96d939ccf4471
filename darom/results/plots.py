"""The paper's figures. Every function takes data (DataFrames, arrays), draws
with matplotlib/seaborn, labels axes with units, and saves atomically to the
given paths (PNG at 150 dpi; PDF where the path says so)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

from darom.utils import atomic_write  # noqa: E402

sns.set_theme(style="whitegrid", context="paper")


def save_figure(fig: plt.Figure, paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Save ``fig`` atomically to each path (format from the suffix) and close it. A PDF carries no
    creation date, so the same figure is the same file byte for byte (as a PNG is)."""
    out = []
    for p in paths:
        p = Path(p)
        fmt = p.suffix.lstrip(".") or "png"
        meta = {"CreationDate": None} if fmt == "pdf" else None
        out.append(atomic_write(p, lambda tmp, fmt=fmt, meta=meta: fig.savefig(tmp, format=fmt, dpi=150,
                                                                                bbox_inches="tight", metadata=meta)))
    plt.close(fig)
    return out


def smooth(values: pd.Series, window: int = 20) -> pd.Series:
    """Rolling mean over ``window`` episodes (min 1) for readable learning curves."""
    return values.rolling(window, min_periods=1).mean()


def fig_learning_curves(curves: Mapping[tuple[str, str], pd.DataFrame], labels: Mapping[str, str],
                        columns: Sequence[str], rows: Sequence[tuple[str, str]],
                        paths: Iterable[str | os.PathLike], window: int = 20,
                        title: str | None = None) -> list[Path]:
    """Grid of learning curves: one column per ``columns`` entry (e.g. a difficulty), one
    row per ``(curve column, y label)``; one line per method.

    :param curves: ``{(method, column): curves DataFrame}`` with ``env_steps`` and the row columns
    :param labels: method name -> legend label
    """
    fig, axes = plt.subplots(len(rows), len(columns), figsize=(4.2 * len(columns), 2.8 * len(rows)),
                             squeeze=False, sharex="col")
    palette = dict(zip(labels, sns.color_palette("tab10", len(labels))))
    longest = max([float(df["env_steps"].max()) for df in curves.values() if not df.empty] or [0.0])
    scale, unit = (1e6, "millions") if longest >= 2e5 else (1e3, "thousands")  # the paper plots millions
    for j, col in enumerate(columns):
        for i, (key, ylabel) in enumerate(rows):
            ax = axes[i][j]
            for method, label in labels.items():
                df = curves.get((method, col))
                if df is None or df.empty or df[key].isna().all():
                    continue
                ax.plot(df["env_steps"] / scale, smooth(df[key], window), label=label, color=palette[method], lw=1.3)
            if i == 0:
                ax.set_title(str(col).title())
            if j == 0:
                ax.set_ylabel(ylabel)
            if i == len(rows) - 1:
                ax.set_xlabel(f"environment steps ({unit})")
    handles, names = [], []
    for ax in axes.flat:
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names:
                handles.append(h), names.append(n)
    if handles:
        fig.legend(handles, names, loc="lower center", ncol=min(len(names), 4), bbox_to_anchor=(0.5, 0.0),
                   frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.03 + 0.03 * ((len(names) + 3) // 4), 1, 1))
    return save_figure(fig, paths)


CURVE_ROWS = [("episode_return", "average return"), ("critic_loss", "critic loss"), ("actor_loss", "actor loss")]
HELDOUT_PANELS = [("success_rate", "held-out success (%)"), ("collision_rate", "held-out collisions (%)"),
                  ("no_merge_rate", "held-out no merge (%)")]


def fig_heldout_curves(evals: pd.DataFrame, paths: Iterable[str | os.PathLike], title: str | None = None) -> list[Path]:
    """In-training evaluations on fixed held-out episodes (the runs' ``evals.csv``) against env steps:
    one panel per outcome rate, one line per ``label`` (mean over its ``seed`` values, band min to max).

    :param evals: rows with ``label``, ``seed``, ``env_steps`` and the rates of :data:`HELDOUT_PANELS` (%)
    :param paths: files to write (format from the suffix)
    :param title: figure title
    """
    groups = list(evals.groupby("label", sort=False)) if len(evals) else []
    legend_rows = (len(groups) + 2) // 3  # the legend goes under the panels, 3 entries a row
    fig, axes = plt.subplots(1, len(HELDOUT_PANELS), figsize=(4.3 * len(HELDOUT_PANELS), 3.4 + 0.22 * legend_rows),
                             sharex=True)
    palette = sns.color_palette("tab10", max(len(groups), 1))
    for ax, (col, ylabel) in zip(axes, HELDOUT_PANELS):
        for color, (label, g) in zip(palette, groups):
            stats = g.groupby("env_steps")[col].agg(["mean", "min", "max"])
            n = int(g["seed"].nunique())
            ax.plot(stats.index / 1e3, stats["mean"], color=color, marker="o", ms=3,
                    label=f"{label} ({n} seed{'s' if n > 1 else ''})")
            if n > 1:
                ax.fill_between(stats.index / 1e3, stats["min"], stats["max"], color=color, alpha=0.15, lw=0)
        ax.set_xlabel("environment steps (thousands)")
        ax.set_ylabel(ylabel)
        ax.set_ylim(-3, 103)
    if groups:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=min(len(groups), 3),
                   fontsize="small", frameon=False)
    if title:
        fig.suptitle(title, fontsize="medium")
    fig.tight_layout(rect=(0, 0.065 * legend_rows * 3.4 / (3.4 + 0.22 * legend_rows), 1, 1))
    return save_figure(fig, paths)


def fig_heldout_per_method(evals: pd.DataFrame, paths: Iterable[str | os.PathLike], title: str | None = None,
                           ncols: int = 5) -> list[Path]:
    """Small multiples of in-training held-out evaluations: one panel per ``label`` (a method), one
    line per training seed of its success rate, and the mean collision rate over the seeds (dashed).

    :param evals: rows with ``label``, ``seed``, ``env_steps``, ``success_rate`` and ``collision_rate`` (%)
    :param paths: files to write (format from the suffix)
    :param title: figure title
    :param ncols: panels per row
    """
    groups = list(evals.groupby("label", sort=False)) if len(evals) else []
    n = max(len(groups), 1)
    ncols = min(ncols, n)
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.9 * ncols, 2.4 * nrows + 0.9), sharex=True, sharey=True,
                             squeeze=False)
    seeds = sorted(evals["seed"].unique()) if len(evals) else []
    palette = dict(zip(seeds, sns.color_palette("tab10", max(len(seeds), 1))))
    for ax, (label, g) in zip(axes.flat, groups):
        for seed, gs in g.groupby("seed"):
            gs = gs.sort_values("env_steps")
            ax.plot(gs["env_steps"] / 1e3, gs["success_rate"], color=palette[seed], marker="o", ms=3, lw=1.2,
                    label=f"success, seed {seed}")
        coll = g.groupby("env_steps")["collision_rate"].mean()
        ax.plot(coll.index / 1e3, coll.values, color="0.4", ls="--", lw=1, label="collisions, mean of seeds")
        n_seeds = g["seed"].nunique()
        ax.set_title(f"{label} ({n_seeds} seed{'s' if n_seeds > 1 else ''})", fontsize="small")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(groups):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("env steps (thousands)")
    for ax in axes[:, 0]:
        ax.set_ylabel("held-out rate (%)")
    if groups:
        handles, labels = {}, {}
        for ax in axes.flat[:len(groups)]:
            for h, lab in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(lab, h)
        fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=len(handles), fontsize="small",
                   frameon=False)
    if title:
        fig.suptitle(title, fontsize="medium")
    fig.tight_layout(rect=(0, 0.5 / (2.4 * nrows + 0.9), 1, 1))
    return save_figure(fig, paths)


def fig_main_performance(curves: Mapping[tuple[str, str], pd.DataFrame], labels: Mapping[str, str],
                         paths: Iterable[str | os.PathLike], difficulties: Sequence[str] = ("easy", "medium", "hard"),
                         window: int = 20) -> list[Path]:
    """The paper's main-performance figure: rows return / critic loss / actor loss, columns difficulties."""
    return fig_learning_curves(curves, labels, difficulties, CURVE_ROWS, paths, window)


def fig_ablation(curves: Mapping[str, pd.DataFrame], labels: Mapping[str, str], paths: Iterable[str | os.PathLike],
                 window: int = 20) -> list[Path]:
    """The paper's Hard-mode ablation figure: average return against env steps per variant."""
    return fig_learning_curves({(m, "hard"): df for m, df in curves.items()}, labels, ["hard"],
                               [("episode_return", "average return")], paths, window,
                               title="Ablation study (Hard)")


def fig_delay_profiles(samples: Mapping[str, tuple[np.ndarray, np.ndarray]], max_delay: int,
                       paths: Iterable[str | os.PathLike], dt: float = 0.1) -> list[Path]:
    """Per profile, the state delay d_t beside the effective delay ω_t (the age of what the agent holds).

    :param samples: profile name -> (d, omega) samples in steps (:func:`darom.delay.effective.simulate_omega`)
    :param max_delay: Ω_max in steps
    :param paths: where to save the figure
    :param dt: Δt (s), for the seconds axis
    """
    names = list(samples)
    fig, axes = plt.subplots(1, len(names), figsize=(2.7 * len(names), 2.9), sharey=True, squeeze=False)
    bins = np.arange(-0.5, max_delay + 1.5)
    colors = sns.color_palette()
    for ax, name in zip(axes[0], names):
        d, omega = samples[name]
        for values, label, color in ((d, "d_t (state delay)", colors[0]), (omega, "ω_t (effective)", colors[1])):
            ax.hist(values, bins=bins, density=True, histtype="stepfilled", alpha=0.45, color=color,
                    edgecolor=color, label=f"{label}, mean {np.mean(values):.1f}")
            ax.axvline(float(np.mean(values)), color=color, ls="--", lw=1.2)
        ax.set_title(name)
        ax.set_xlabel(f"delay (steps of {dt:g} s)")
        sec = ax.secondary_xaxis("top", functions=(lambda s: s * dt, lambda x: x / dt))
        sec.set_xlabel("delay (s)")
        ax.legend(fontsize=7, loc="upper right")
    axes[0][0].set_ylabel("probability")
    fig.tight_layout()
    return save_figure(fig, paths)


def fig_toy_curves(bands: pd.DataFrame, paths: Iterable[str | os.PathLike], max_delay: int | None = None,
                   profile: str = "uniform") -> list[Path]:
    """Learning curves of the toy task: mean over training seeds and min..max band, one per view.

    :param bands: :func:`darom.experiments.toy.curve_bands` output (view, env_steps, mean, low, high, n_seeds)
    :param paths: where to save the figure
    :param max_delay: Ω_max (steps of 0.05 s), for the title
    :param profile: delay profile name, for the title
    """
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    for view, df in bands.groupby("view", sort=False):
        steps = df["env_steps"] / 1e3
        line, = ax.plot(steps, df["mean"], lw=1.5, label=f"{view} ({int(df['n_seeds'].iloc[0])} seeds)")
        ax.fill_between(steps, df["low"], df["high"], color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel("environment steps (thousands)")
    ax.set_ylabel("episode return")
    delay = "" if max_delay is None else f", {profile} d_t up to Ω_max = {max_delay} steps ({max_delay * 0.05:g} s)"
    ax.set_title("Pendulum under random observation delay" + delay, fontsize=9)
    ax.legend(title="view (mean, min..max band)", fontsize=8, title_fontsize=8)
    fig.tight_layout()
    return save_figure(fig, paths)


def fig_scenario(lanes: Sequence[tuple[np.ndarray, float]], paths: Iterable[str | os.PathLike],
                 annotations: Mapping[str, tuple[float, float]] | None = None) -> list[Path]:
    """The road drawn from the network's lane shapes (:func:`darom.scenario.render.lane_shapes`)."""
    from matplotlib.patches import Polygon

    fig, ax = plt.subplots(figsize=(11, 2.8))
    for shape, width in lanes:
        d = np.diff(shape, axis=0)
        n = np.stack([-d[:, 1], d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True) * width / 2
        n = np.vstack([n, n[-1:]])
        ax.add_patch(Polygon(np.vstack([shape + n, (shape - n)[::-1]]), closed=True, fc="0.35", ec="white", lw=0.6))
    for text, (x, y) in (annotations or {}).items():
        ax.annotate(text, (x, y), fontsize=8, ha="center", color="black",
                    bbox=dict(boxstyle="round", fc="white", alpha=0.8))
    ax.autoscale_view()
    ys = [y for _, (_, y) in (annotations or {}).items()]
    ax.set_ylim(min([-14.0] + [y - 3 for y in ys]), max([20.0] + [y + 4 for y in ys]))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("On-ramp merging scenario (SUMO network)")
    fig.tight_layout()
    return save_figure(fig, paths)


def fig_reward_components(steps: pd.DataFrame, weights: Mapping[str, float], paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Weighted reward components w_k·r_k of one episode against simulated time."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for key, w in weights.items():
        col = f"r_{key}"
        if col in steps:
            axes[0].plot(steps["time"], w * steps[col], label=key, lw=1.2)
    axes[0].set_ylabel("weighted reward per step")
    axes[0].legend(ncol=len(weights), fontsize=8)
    axes[1].plot(steps["time"], steps["darom_reward"].cumsum(), color="black")
    axes[1].set_ylabel("return so far")
    axes[1].set_xlabel("simulated time (s)")
    fig.tight_layout()
    return save_figure(fig, paths)


def fig_reliable(iqm: pd.DataFrame, poi: pd.DataFrame, paths: Iterable[str | os.PathLike],
                 title: str | None = None) -> list[Path]:
    """rliable's view of one difficulty: left, the IQM of the run scores (success rate, %)
    per method with its stratified-bootstrap 95 % interval; right, P(DAROM-GRU > Y) per
    method Y with its interval (drawn by ``rliable.plot_utils``), 0.5 marked.

    :param iqm: :func:`darom.results.stats.iqm_estimates` output
    :param poi: :func:`darom.results.stats.improvement_probabilities` output
    """
    from rliable import plot_utils

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 0.45 * max(len(iqm), len(poi)) + 1.8),
                                      gridspec_kw={"width_ratios": [1, 1.2]})
    colors = sns.color_palette("colorblind", len(iqm))
    y = np.arange(len(iqm))
    left.barh(y, iqm["iqm_high"] - iqm["iqm_low"], left=iqm["iqm_low"], height=0.6, color=colors, alpha=0.75)
    left.vlines(iqm["iqm"], y - 0.3, y + 0.3, color="black", lw=1.5)
    left.set_yticks(y, [f"{lab} (n={n})" for lab, n in zip(iqm["label"], iqm["n_runs"])])
    left.set_xlim(-2, 102)
    left.set_xlabel("IQM of success rate over runs (%)")
    left.set_title("IQM, 95 % stratified-bootstrap CI")
    left.invert_yaxis()
    probs = {f"{a},{b}": p for a, b, p in zip(poi["label_x"], poi["label_y"], poi["probability"])}
    intervals = {f"{a},{b}": np.array([lo, hi]) for a, b, lo, hi in
                 zip(poi["label_x"], poi["label_y"], poi["probability_low"], poi["probability_high"])}
    if probs:
        plot_utils.plot_probability_of_improvement(probs, intervals, ax=right, xlabel="P(DAROM-GRU > Y)",
                                                   left_ylabel="X", right_ylabel="Y", ticklabelsize="small",
                                                   labelsize="small")
        right.axvline(0.5, color="0.3", ls="--", lw=1)
    right.set_title("probability of improvement (success rate)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, paths)


def fig_warmup_convergence(table: pd.DataFrame, warmup_s: float | Mapping[str, float],
                           paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The merge section filling from empty: vehicles (all mainline lanes), flow and mean speed against
    time, one colour per difficulty (mean over seeds, band = min..max), the ego's entry marked.

    :param table: rows of :func:`darom.scenario.warmup.convergence_table`
    :param warmup_s: the warm-up (s) where the ego enters, one value or one per difficulty
    """
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharex=True)
    per_t = table.groupby(["difficulty", "seed", "t_s"], sort=False).agg(
        vehicles=("vehicles", "sum"), flow_vph=("flow_vph", "sum"), speed_mps=("speed_mps", "mean")).reset_index()
    labels = {"vehicles": "vehicles in the merge section", "flow_vph": "flow, all lanes (veh/h)",
              "speed_mps": "mean speed (m/s)"}
    for i, (difficulty, g) in enumerate(per_t.groupby("difficulty", sort=False)):
        colour = f"C{i}"
        for ax, col in zip(axes, labels):
            stats = g.groupby("t_s")[col].agg(["mean", "min", "max"])
            ax.plot(stats.index, stats["mean"], color=colour, label=difficulty.title())
            ax.fill_between(stats.index, stats["min"], stats["max"], color=colour, alpha=0.15, lw=0)
        t_in = warmup_s[difficulty] if isinstance(warmup_s, Mapping) else warmup_s
        for ax in axes:
            ax.axvline(t_in, color=colour, ls="--", lw=1)
    for ax, (col, label) in zip(axes, labels.items()):
        ax.set_xlabel("simulated time from an empty road (s)")
        ax.set_ylabel(label)
    axes[0].legend(title="dashed: ego entry")
    fig.tight_layout()
    return save_figure(fig, paths)
