"""The README's and the documentation's numbers, generated from committed files:
``python -m darom report`` (the preset is the one the tables in ``figures/`` record, or ``--preset``).

Blocks between markers ``<!-- name:start -->`` … ``<!-- name:end -->`` are rewritten
from the files they name, never typed by hand. In ``README.md``:

- ``results``: the claims' verdicts (:mod:`darom.results.claims`), the Hard rows of the main
  table and one line on the preset, budget and seeds behind them;
- ``paper-gap``: per table, in how many rows the paper's success rate lies inside our
  interval and the largest gaps (``data/paper_results.csv``);
- ``tutorials``: links to the published executed notebooks (:mod:`darom.results.tutorials`).

In the documentation pages of ``docs/`` (each updated only if the page exists, so a
smoke run's scratch README touches no page; :data:`DOC_BLOCKS`):

- ``results.md``: ``results-full`` (every table, the rliable table, the figures) and
  ``paper-gap-full`` (ours beside the paper's, row by row);
- ``reproducing.md``: ``presets`` (every preset's budget, seeds and evaluation, from
  :data:`darom.experiments.presets.PRESETS`);
- ``scenario.md``: ``scenario-choices`` (``figures/scenario_choices.csv``) and
  ``mpc-compensation`` (``figures/mpc_delay_compensation.csv``);
- ``measurements.md``: ``measurements`` (every JSON and text output in
  ``docs/measurements/`` and ``figures/bench_env_hard.json``);
- ``cluster.md``: ``cluster-size`` (the paper preset's core-hours, from the measured SAC rates in
  ``docs/measurements/bench_train_steps300_cpu.json`` and the runs of the grid).

Everything outside the markers is left as it is. Each number says which file and
command produced it. The output depends only on the files read, so a second run
changes nothing (:func:`update_readme` returns whether any text changed).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from darom.utils import atomic_write_text

BLOCKS = ("results", "paper-gap", "tutorials")
DOC_PAGES = ("results.md", "reproducing.md", "scenario.md", "measurements.md", "cluster.md")
TABLES = {  # table -> (table kind, notebook, caption)
    "table_main_results": ("main", "03_main_results", "Main results (every method × Easy / Medium / Hard)"),
    "table_ablation": ("ablation", "04_ablations", "Ablations, Hard"),
    "table_delay_profiles": ("delay_profiles", "05_delay_profiles",
                             "Delay profiles, Hard: DAROM-GRU trained on uniform delays"),
}
PAPER_STEPS = 7_000_000


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between ``<!-- name:start -->`` and ``<!-- name:end -->`` replaced."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"README needs exactly one {start} followed by one {end}")
    head, rest = text.split(start)
    _, tail = rest.split(end)
    return f"{head}{start}\n{body.strip()}\n{end}{tail}"


def _rel(path: Path, readme_dir: Path) -> str:
    return Path(os.path.relpath(path.resolve(), readme_dir.resolve())).as_posix()


def _budget(df: pd.DataFrame) -> str:
    """What budget produced a table, from the columns :func:`darom.results.tables.summaries_frame` records."""
    if "timesteps" not in df or df["timesteps"].isna().all():
        return "the table does not record its training budget (it predates the `preset`/`timesteps` columns)"
    steps = df.dropna(subset=["timesteps"]).groupby("difficulty", sort=False)["timesteps"].agg(["min", "max"])
    parts = [f"{d.title()} {int(r['min']):,}" + (f"–{int(r['max']):,}" if r["max"] != r["min"] else "")
             for d, r in steps.iterrows()]
    most = float(df["timesteps"].max())
    return f"SAC steps per agent: {', '.join(parts)} (at most {100 * most / PAPER_STEPS:.2g} % of the paper's 7M)"


def _sentence(text: str) -> str:
    """``text`` with its first letter upper-case and the rest as it is (``str.capitalize`` lowers "SAC")."""
    return text[:1].upper() + text[1:]


def _command(preset: str, notebook: str) -> str:
    return f"`./run_all.sh --preset {preset}`, notebook `{notebook}`"


TABLE_NAMES = ("table_main_results", "table_ablation", "table_delay_profiles")


def tables_preset(figures: str | os.PathLike) -> str:
    """The preset the tables in ``figures`` record (their ``preset`` column), so that ``report``
    needs no ``--preset`` for the committed ones (the headline preset, whichever that is).

    :raises ValueError: tables of two presets side by side, or no table that records one
    """
    found: dict[str, str] = {}
    for name in TABLE_NAMES:
        path = Path(figures) / f"{name}.csv"
        if path.exists():
            df = pd.read_csv(path)
            if "preset" in df:
                found.update({str(v): name for v in df["preset"].dropna().unique()})
    if len(found) != 1:
        what = ", ".join(f"{v} ({n}.csv)" for v, n in sorted(found.items())) or "none"
        raise ValueError(f"cannot tell which preset the tables in {figures} come from (found: {what}): "
                         "pass --preset")
    return next(iter(found))


def _check_preset(df: pd.DataFrame, preset: str, name: str) -> None:
    if "preset" in df and df["preset"].notna().any():
        found = sorted(set(df["preset"].dropna().astype(str)))
        if found != [preset]:
            raise ValueError(f"{name}.csv comes from preset {', '.join(found)}, not {preset!r}: "
                             f"pass --preset {found[0]}")


def results_full_block(figures: Path, preset: str, readme_dir: Path) -> str:
    """The ``results-full`` block of ``docs/results.md`` (see the module docstring)."""
    from darom.results.claims import claims_markdown, write_claims
    from darom.results.tables import format_table, label_ablation, protocol_note

    out = [f"Generated by `python -m darom report --preset {preset}` from the tables in "
           f"`{_rel(figures, readme_dir)}/`; each table says which command wrote it.", ""]
    main = figures / "table_main_results.csv"
    if main.exists():
        out += [road_line(pd.read_csv(main)).replace("](docs/roads.md)", "](roads.md)"), ""]
    out += ["### The paper's claims on Hard (`table_claims.md`)", "",
            claims_markdown(write_claims(figures)).strip(), ""]
    for name, (kind, notebook, caption) in TABLES.items():
        path = figures / f"{name}.csv"
        out += [f"### {caption} (`{name}.md`)", ""]
        if not path.exists():
            out += [f"Not produced yet: {_command(preset, notebook)} writes it.", ""]
            continue
        df = pd.read_csv(path)
        _check_preset(df, preset, name)
        if kind == "ablation":
            label_ablation(df)
        out += [f"Produced by {_command(preset, notebook)}; {_budget(df)}.", "",
                format_table(df, kind).to_markdown(index=False, disable_numparse=True), "",
                protocol_note(df).strip(), ""]
    poi = figures / "table_probability_of_improvement.md"
    out += ["### rliable: IQM and probability of improvement, Hard (`table_probability_of_improvement.md`)", ""]
    if poi.exists():
        out += [f"Produced by {_command(preset, '03_main_results')} with rliable (`darom.results.stats`): score per run = "
                "success rate (%), stratified-bootstrap 95 % intervals, seed 0.", "",
                poi.read_text().strip(), ""]
    else:
        out += [f"Not produced yet: {_command(preset, '03_main_results')} writes it.", ""]
    out += ["### Figures", ""]
    for fig, alt in [("fig_reliable_hard.png", "rliable, Hard"), ("fig_main_performance.png", "main performance"),
                     ("fig_ablation_hard.png", "ablation")]:
        if (figures / fig).exists():
            out.append(f"![{alt}]({_rel(figures / fig, readme_dir)})")
    example = figures / "table_augmented_state_example.csv"
    out += ["", "### The formulation and the scenario (notebooks `00_formulation`, `01_environment`)", ""]
    if example.exists():
        out += ["The paper's example of the augmented state, recomputed (`table_augmented_state_example.md`):", "",
                pd.read_csv(example).to_markdown(index=False), ""]
    for fig, alt in [("fig_delay_profiles.png", "delay profiles"), ("fig_scenario.png", "scenario"),
                     ("episode_mpc.gif", "an MPC episode")]:
        if (figures / fig).exists():
            out.append(f"![{alt}]({_rel(figures / fig, readme_dir)})")
    return "\n".join(out)


def paper_gap_block(figures: Path, preset: str, rows: bool = False) -> str:
    """The ``paper-gap`` block (per table: rows inside our interval, largest gaps) and, with
    ``rows``, the ``paper-gap-full`` block (also ours beside the paper's, row by row)."""
    from darom.results.tables import compare_with_paper

    out = [f"Generated by `python -m darom report --preset {preset}` from the tables and "
           "`data/paper_results.csv` (the paper's numbers as printed).", ""]
    for name, (kind, notebook, caption) in TABLES.items():
        path = figures / f"{name}.csv"
        if not path.exists():
            continue
        df = pd.read_csv(path)
        both = compare_with_paper(df, kind).merge(
            df[["method", "difficulty", "delay_profile", "label", "success_rate_ci95"]],
            on=["method", "difficulty", "delay_profile"])
        ours, paper = both["success_rate (ours)"], both["success_rate (paper)"]
        inside = (paper - ours).abs() <= both["success_rate_ci95"].fillna(0.0)
        gap = (ours - paper).abs().sort_values(ascending=False)
        worst = [f"{both.loc[i, 'label']}" + (f" ({both.loc[i, 'difficulty'].title()})" if kind == "main" else "")
                 + (f" ({both.loc[i, 'delay_profile']})" if kind == "delay_profiles" else "")
                 + f": {ours[i]:.1f} vs {paper[i]:.1f}" for i in gap.index[:3] if gap[i] > 0]
        from darom.results.tables import road_of

        road = "" if road_of(df) == "paper" else f", on the {road_of(df)} road (beyond the paper)"
        out += [f"- **{caption}** (from {_command(preset, notebook)}{road}): the paper's success rate lies inside our "
                f"interval in {int(inside.sum())} of {len(both)} rows; largest gaps (ours vs paper, %): "
                f"{'; '.join(worst) or 'none'}. {_sentence(_budget(df))}."]
    if not rows:
        return "\n".join(out)
    out += ["", "| Table | Row | success % (ours / paper) | collision % | return |", "|---|---|---|---|---|"]
    for name, (kind, _, _) in TABLES.items():
        path = figures / f"{name}.csv"
        if not path.exists():
            continue
        df = pd.read_csv(path)
        both = compare_with_paper(df, kind).merge(df[["method", "difficulty", "delay_profile", "label"]],
                                                  on=["method", "difficulty", "delay_profile"])
        for _, r in both.iterrows():
            row = r["label"] + (f", {r['difficulty'].title()}" if kind == "main" else "") + \
                (f", {r['delay_profile']}" if kind == "delay_profiles" else "")
            cells = [f"{_num(r[f'{m} (ours)'])} / {_num(r[f'{m} (paper)'])}"
                     for m in ("success_rate", "collision_rate", "avg_return")]
            out.append(f"| {kind} | {row} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _seeds_line(df: pd.DataFrame) -> str:
    """How many training seeds and evaluation episodes are behind a table's learned rows."""
    learned = df[df["protocol"].astype(str) != "deterministic controller, different episodes"] \
        if "protocol" in df else df.iloc[0:0]
    if learned.empty:
        return "the table does not record its seeds"
    n = "/".join(map(str, sorted(set(learned["n_seeds"].dropna().astype(int)))))
    episodes = "/".join(map(str, sorted(set(learned["n_episodes"].dropna().astype(int)))))
    if set(learned["protocol"].astype(str)) == {"independent training seeds"}:
        return f"{n} independent training seeds per row, each evaluated on {episodes} episodes"
    return (f"one training seed per row, its model evaluated {n} times on {episodes} different episodes "
            "(the paper's protocol: the interval says nothing about training variance)")


def results_block(figures: Path, preset: str, readme_dir: Path) -> str:
    """The README's ``results`` block: the claims and the Hard rows of the main table."""
    from darom.results.claims import claims_frame, headed, write_claims
    from darom.results.tables import format_table, protocol_note

    docs = _rel(readme_dir / "docs" / "results.md", readme_dir)
    out = [f"Generated by `python -m darom report --preset {preset}` from the tables in "
           f"`{_rel(figures, readme_dir)}/`; every table, the rliable statistics and the figures: "
           f"[{docs}]({docs}).", ""]
    main = figures / "table_main_results.csv"
    df = pd.read_csv(main) if main.exists() else None
    if df is not None:
        _check_preset(df, preset, "table_main_results")
        out += [f"**Headline run:** `./run_all.sh --preset {preset}`; {_budget(df)}; {_seeds_line(df)}.", ""]
        out += [road_line(df), ""]
    claims = claims_frame(write_claims(figures))[["claim", "statement", "verdict", "numbers", "settle"]]
    out += ["**The paper's claims on Hard** (`table_claims.md`; the test behind each verdict is in "
            f"[{docs}]({docs})):", "",
            headed(claims).to_markdown(index=False, disable_numparse=True), ""]
    out += ["**Main results, Hard rows** (`table_main_results.md`):", ""]
    if df is None:
        out += [f"Not produced yet: {_command(preset, '03_main_results')} writes it."]
    else:
        hard = df[df["difficulty"] == "hard"]
        table = format_table(hard, "main").drop(columns=["Difficulty"], errors="ignore")
        out += [table.to_markdown(index=False, disable_numparse=True), "", protocol_note(hard).strip()]
    return "\n".join(out)


def road_line(df: pd.DataFrame) -> str:
    """One line naming the road a table was computed on (:func:`darom.results.tables.road_of`)."""
    from darom.results.tables import road_of

    road = road_of(df)
    if road == "paper":
        return ("**Road:** the paper's (`road = \"paper\"`, the release's: the ego enters at t = 10 s into "
                "traffic from an empty road).")
    return (f"**Road: {road}, not the paper's.** These tables were computed on the steady road "
            "(`road = \"steady\"`, the ego after 120–130 s of traffic: this package's extension beyond the "
            "paper), before the paper's road became the default; the paper-road tables are made by "
            "`./run_all.sh` and replace them. See [docs/roads.md](docs/roads.md).")


def presets_block() -> str:
    """The ``presets`` block of ``docs/reproducing.md``, from :data:`darom.experiments.presets.PRESETS`."""
    from darom.experiments.presets import PRESETS

    def steps(p: dict[str, Any]) -> str:
        t = p["timesteps"]
        text = f"{t:,}" if not isinstance(t, dict) else ", ".join(f"{d.title()} {n:,}" for d, n in t.items())
        return text + (f"; per method: {p['timesteps_by_method']}" if p["timesteps_by_method"] else "")

    out = ["Generated by `python -m darom report` from `darom/experiments/presets.py` (`PRESETS`).", "",
           "| preset | SAC steps per agent | learning rate, batch, buffer | training seeds | held-out evaluation "
           "during training | table evaluation per row | interval over |", "|---|---|---|---|---|---|---|"]
    for name, p in PRESETS.items():
        sac = p["sac"]
        held = (f"every {p['eval_freq']:,} steps on {p['eval_episodes']} episodes" if p["eval_freq"] else "none")
        seeds = len(p["train_seeds"])
        per_row = (f"{p['table_episodes']} episodes × {seeds} training seeds" if p["table_protocol"] ==
                   "training_seeds" and seeds > 1 else f"{p['table_episodes']} episodes × {p['table_repeats']} "
                   "re-runs of one model")
        over = "training seeds (Student-t)" if p["table_protocol"] == "training_seeds" and seeds > 1 else \
            "re-runs of one model (the paper's 1.96)"
        out.append(f"| `{name}` | {steps(p)} | {sac['learning_rate']:g}, {sac['batch_size']}, "
                   f"{sac['buffer_size']:,} | {seeds} | {held} | {per_row} | {over} |")
    return "\n".join(out)


def _rate_triple(r: pd.Series) -> str:
    return f"{r['success_rate']:.0f} / {r['collision_rate']:.0f} / {r['no_merge_rate']:.0f}"


def scenario_choices_block(figures: Path) -> str:
    """The ``scenario-choices`` block of ``docs/scenario.md`` from ``figures/scenario_choices.csv``."""
    path = figures / "scenario_choices.csv"
    if not path.exists():
        return "_Not measured yet: `scripts/scenario_choices.py` writes `figures/scenario_choices.csv`._"
    df = pd.read_csv(path, keep_default_na=False)
    policies = [p for p in ("mpc_delay", "mpc_no_delay", "scripted") if p in set(df["policy"])]
    names = {"mpc_delay": "MPC, delays", "mpc_no_delay": "MPC, no delay", "scripted": "scripted, no delay"}
    out = [f"Generated by `python -m darom report` from `{path.as_posix().split('/')[-2]}/{path.name}` "
           "(written by `scripts/scenario_choices.py`, command in its docstring). Success / collision / "
           "no merge % and mean ego speed (m/s) per policy; `overrides` are the env keys of the variant.", "",
           "| road | variant | overrides | difficulty | episodes | " + " | ".join(names[p] for p in policies)
           + " | speed m/s (" + " / ".join(names[p].split(",")[0] if p != "mpc_no_delay" else "MPC no delay"
                                           for p in policies) + ") |",
           "|---|---|---|---|---|" + "---|" * (len(policies) + 1)]
    keys = ["road", "variant", "overrides", "difficulty", "episodes"]
    order = {d: i for i, d in enumerate(("easy", "medium", "hard"))}
    groups = sorted(df.groupby(keys, sort=False), key=lambda g: (list(df["variant"]).index(g[0][1]),
                                                                  order.get(g[0][3], 9)))
    for key, g in groups:
        by = {r["policy"]: r for _, r in g.iterrows()}
        cells = [_rate_triple(by[p]) if p in by else "–" for p in policies]
        speeds = " / ".join(f"{by[p]['avg_velocity']:.1f}" if p in by else "–" for p in policies)
        over = key[2] if key[2] not in ("", "{}") else "(none)"
        out.append(f"| {key[0]} | `{key[1]}` | `{over}` | {key[3].title()} | {key[4]} | " + " | ".join(cells)
                   + f" | {speeds} |")
    return "\n".join(out)


def mpc_compensation_block(figures: Path) -> str:
    """The ``mpc-compensation`` block of ``docs/scenario.md`` (``figures/mpc_delay_compensation.csv``)."""
    path = figures / "mpc_delay_compensation.csv"
    if not path.exists():
        return "_Not measured yet (`figures/mpc_delay_compensation.csv`)._"
    df = pd.read_csv(path)
    return ("Generated by `python -m darom report` from `figures/mpc_delay_compensation.csv` (Hard, uniform "
            "delays up to 2 s, evaluation seed 11: `python -m darom evaluate --method mpc --difficulty hard "
            "--episodes 100 --seeds 11 --workers 2 --json`, and the same with `--env warmup_s=60`; the "
            "`env` column says which).\n\n" + df.to_markdown(index=False))


MEASUREMENT_COMMANDS = {  # output file -> the command that wrote it (the files do not record it)
    "bench_env_hard.json": "python -m darom bench env --difficulty hard --steps 3000 --episodes 3 --json",
    "bench_evaluate_mpc.json": "python -m darom bench evaluate --method mpc --steps 300 --episodes 4 --json",
    "bench_train_steps300_cpu.json": "python -m darom bench train --steps 300 --json",
    "bench_train_ablation_steps90_cpu.json": "python -m darom bench train --steps 90 --ablate --json",
    "bench_train_ablation_compile_steps90_cpu.json": "python -m darom bench train --steps 90 --ablate --json "
                                                     "(with the torch.compile variant)",
    "compile_train_step.txt": "python docs/measurements/compile_train_step.py mlp 512",
    "gru_kernels.txt": "python docs/measurements/gru_kernels.py",
    "compiled_update.txt": "python docs/measurements/compiled_update.py ENCODER BATCH VARIANT (the file "
                           "names each run's arguments)",
    "sc_collisions.txt": "PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/sc_collisions.py "
                         "(over the quick preset's cached runs)",
}


def _cell(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return f"{v:,}" if abs(v) >= 10_000 else str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, dict)):
        return "`" + json.dumps(v) + "`"
    return str(v).replace("|", "\\|")


def _records(d: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], dict[str, Any]]]:
    """The leaf dicts of a JSON object (their scalar values), each with its path of keys."""
    if not isinstance(d, dict):
        return [(path, {"value": d})]
    flat = {k: v for k, v in d.items() if not isinstance(v, dict)}
    out = [(path, flat)] if flat else []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _records(v, path + (str(k),))
    return out


def json_markdown(data: Any) -> str:
    """A JSON object as Markdown tables: one row per leaf dict (rows and columns swapped when wide)."""
    recs = _records(data)
    out: list[str] = []
    top = [(p, r) for p, r in recs if not p]
    nested = [(p, r) for p, r in recs if p]
    if top:
        out += ["| key | value |", "|---|---|"] + [f"| `{k}` | {_cell(v)} |" for k, v in top[0][1].items()] + [""]
    by_keys: dict[tuple[str, ...], list[tuple[tuple[str, ...], dict[str, Any]]]] = {}
    for p, r in nested:  # records with the same keys form one table
        by_keys.setdefault(tuple(r), []).append((p, r))
    for keys, group in by_keys.items():
        names = [" / ".join(p) for p, _ in group]
        if len(keys) > 8 and len(group) < len(keys):
            out += ["| key | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
            out += [f"| `{k}` | " + " | ".join(_cell(r[k]) for _, r in group) + " |" for k in keys] + [""]
        else:
            out += ["| | " + " | ".join(f"`{k}`" for k in keys) + " |", "|---|" + "---|" * len(keys)]
            out += [f"| {n} | " + " | ".join(_cell(r[k]) for k in keys) + " |" for n, (_, r) in zip(names, group)]
            out += [""]
    return "\n".join(out).strip()


def measurements_block(measurements: Path, figures: Path, page_dir: Path) -> str:
    """The ``measurements`` block of ``docs/measurements.md``: every committed output, as it is."""
    files = sorted(p for p in measurements.iterdir() if p.is_file()) if measurements.is_dir() else []
    bench = figures / "bench_env_hard.json"
    out = ["Generated by `python -m darom report` from every file in "
           f"`{_rel(measurements, page_dir.parent)}/` and `{_rel(bench, page_dir.parent)}`; each section names "
           "its file and the command that wrote it.", ""]
    for path in ([bench] if bench.exists() else []) + files:
        if path.suffix not in (".json", ".txt"):
            continue
        rel = _rel(path, page_dir)
        command = MEASUREMENT_COMMANDS.get(path.name)
        out += [f"### {path.name}", "",
                f"File [`{_rel(path, page_dir.parent)}`]({rel}); command: "
                + (f"`{command}`." if command else "not recorded (see the file and `python -m darom bench --help`)."),
                ""]
        if path.suffix == ".json":
            out += [json_markdown(json.loads(path.read_text())), ""]
        else:
            out += ["```text", path.read_text().rstrip(), "```", ""]
    folders = sorted(p for p in measurements.iterdir() if p.is_dir()) if measurements.is_dir() else []
    if folders:
        out += ["### Run logs and per-run tables", ""]
        for folder in folders:
            names = ", ".join(f"[`{f.name}`]({_rel(f, page_dir)})" for f in sorted(folder.iterdir()) if f.is_file())
            out.append(f"- `{_rel(folder, page_dir.parent)}/`: {names}")
    return "\n".join(out).strip()


def cluster_block(measurements: Path) -> str:
    """The ``cluster-size`` block of ``docs/cluster.md``: core-hours of the paper preset per training seed."""
    from collections import Counter

    from darom.experiments.jobs import table_cells
    from darom.agents.methods import get_method
    from darom.experiments.presets import PRESETS

    path = measurements / "bench_train_steps300_cpu.json"
    if not path.exists():
        return f"_Not measured yet: `{MEASUREMENT_COMMANDS[path.name]}` writes `{path.name}`._"
    rates = json.loads(path.read_text())["batch_512"]
    runs = sorted({(m, d) for kind in ("main", "ablation") for m, d in table_cells(kind) if get_method(m).learned})
    count = Counter(get_method(m).encoder for m, _ in runs)
    steps = PRESETS["paper"]["timesteps"]
    out = [f"Generated by `python -m darom report` from `docs/measurements/{path.name}` "
           f"(`{MEASUREMENT_COMMANDS[path.name]}`: env steps per CPU second of one SAC run at batch 512 on a "
           "stand-in env of the same 134-value state, so SUMO's own cost comes on top; the development "
           "machine's CPU) and the grid's runs (`darom.experiments.jobs.table_cells`): "
           f"{len(runs)} runs of {steps:,} steps per training seed, one core each.", "",
           "| encoder | runs per seed | trainer | env steps per CPU s | hours per run | core-hours per seed |",
           "|---|---|---|---|---|---|"]
    totals: dict[str, float] = {}
    slowest: dict[str, float] = {}
    for trainer in ("stock", "fast"):
        for encoder in ("none", "mlp", "gru", "transformer"):
            if encoder not in rates or not count[encoder]:
                continue
            rate = float(rates[encoder][f"{trainer}_steps_per_cpu_s"])
            hours = steps / rate / 3600
            totals[trainer] = totals.get(trainer, 0.0) + count[encoder] * hours
            slowest[trainer] = max(slowest.get(trainer, 0.0), hours)
            out.append(f"| {encoder} | {count[encoder]} | {trainer} | {rate:.1f} | {hours:,.0f} | "
                       f"{count[encoder] * hours:,.0f} |")
    out += ["", "Per training seed: " + "; ".join(
        f"{trainer} trainer ≈ {totals[trainer]:,.0f} core-hours, the slowest run ≈ {slowest[trainer] / 24:.0f} days"
        for trainer in totals) + ". A loaded machine is slower; a GPU speeds up the gradient step (not measured)."]
    return "\n".join(out)


def doc_blocks(docs: Path, figures: Path, preset: str) -> dict[str, dict[str, str]]:
    """Every generated block of the documentation pages: page name -> block name -> text."""
    return {
        "results.md": {"results-full": results_full_block(figures, preset, docs),
                       "paper-gap-full": paper_gap_block(figures, preset, rows=True)},
        "reproducing.md": {"presets": presets_block()},
        "scenario.md": {"scenario-choices": scenario_choices_block(figures),
                        "mpc-compensation": mpc_compensation_block(figures)},
        "measurements.md": {"measurements": measurements_block(docs / "measurements", figures, docs)},
        "cluster.md": {"cluster-size": cluster_block(docs / "measurements")},
    }


def update_docs(docs: str | os.PathLike, figures: str | os.PathLike = "figures", preset: str = "quick") -> list[Path]:
    """Regenerate the marked blocks of the pages in ``docs`` that exist; returns the pages changed."""
    docs, figures = Path(docs), Path(figures)
    changed = []
    if not (docs / DOC_PAGES[0]).exists() and not any((docs / p).exists() for p in DOC_PAGES):
        return changed
    for page, blocks in doc_blocks(docs, figures, preset).items():
        path = docs / page
        if not path.exists():
            continue
        text = new = path.read_text()
        for name, body in blocks.items():
            new = replace_block(new, name, body)
        if new != text:
            atomic_write_text(path, new)
            changed.append(path)
    return changed


def _num(x: Any) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{float(x):.1f}"


def tutorials_block(tutorials: Path, readme_dir: Path) -> str:
    """The ``tutorials`` block: the published notebooks in reading order."""
    from darom.results.tutorials import notebook_title

    paths = sorted(tutorials.glob("*.ipynb")) if tutorials.exists() else []
    if not paths:
        return f"Not published yet: `./run_all.sh` publishes the executed notebooks to `{_rel(tutorials, readme_dir)}/`."
    return "\n".join(f"{i}. [{notebook_title(p)}]({_rel(p, readme_dir)})" for i, p in enumerate(paths, 1))


def update_readme(readme: str | os.PathLike = "README.md", figures: str | os.PathLike = "figures",
                  preset: str | None = None, tutorials: str | os.PathLike = "docs/tutorials",
                  out: str | os.PathLike | None = None, docs: str | os.PathLike | None = None) -> bool:
    """Regenerate the marked blocks of ``readme`` (written to ``out``, default in place) and of the
    documentation pages in ``docs`` (default: ``docs/`` beside the README, pages that exist only);
    also rewrites ``figures/table_claims.{md,csv}``. Returns whether the README or a page changed.

    :param preset: the preset the tables come from (for the commands; a table that records
        another preset is an error); ``None``: the one they record (:func:`tables_preset`)
    """
    from darom.experiments.presets import get_preset

    if preset is not None:
        get_preset(preset)
    readme, figures, tutorials = Path(readme), Path(figures), Path(tutorials)
    if not readme.exists():
        raise FileNotFoundError(f"{readme} does not exist")
    if not figures.is_dir():
        raise FileNotFoundError(f"figures folder {figures} does not exist")
    preset = tables_preset(figures) if preset is None else preset
    out = Path(out) if out is not None else readme
    text = readme.read_text()
    new = replace_block(text, "results", results_block(figures, preset, out.parent))
    new = replace_block(new, "paper-gap", paper_gap_block(figures, preset))
    new = replace_block(new, "tutorials", tutorials_block(tutorials, out.parent))
    if out != readme or new != text:
        atomic_write_text(out, new)
    pages = update_docs(Path(docs) if docs is not None else readme.parent / "docs", figures, preset)
    return new != text or bool(pages)
