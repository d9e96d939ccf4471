"""Measure how the merge section fills from an empty road (Easy/Medium/Hard, several seeds).

Writes ``figures/warmup_convergence.csv`` (every 2 s, per difficulty and merge-section lane, the mean
over seeds of :func:`darom.scenario.warmup.fill_series`), ``figures/warmup_convergence_summary.csv`` (the converged
time per difficulty) and ``figures/fig_warmup_convergence.png``.

    python scripts/warmup_convergence.py --seeds 0 1 2 3 4 --duration 400
"""
from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from darom.results.plots import fig_warmup_convergence
from darom.scenario.config import default_config
from darom.scenario.warmup import convergence_table, converged_time, lane_means
from darom.utils import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--duration", type=float, default=400.0, help="simulated seconds from an empty road")
    p.add_argument("--out", default=str(ROOT / "figures"))
    args = p.parse_args()
    out = Path(args.out)
    table = convergence_table(["easy", "medium", "hard"], args.seeds, args.duration)
    small = lane_means(table[(table["t_s"] % 2.0).abs() < 1e-6])  # every 2 s, mean over seeds
    atomic_write_text(out / "warmup_convergence.csv", small.to_csv(index=False, float_format="%.2f"))
    rows = []
    for difficulty, g in table.groupby("difficulty", sort=False):
        steady = g[g["t_s"] >= args.duration / 2]
        per_t = steady.groupby(["seed", "t_s"]).agg(vehicles=("vehicles", "sum"), flow=("flow_vph", "sum"))
        rows.append({"difficulty": difficulty, "converged_s": converged_time(g),
                     "steady_vehicles": per_t["vehicles"].mean(), "steady_flow_vph": per_t["flow"].mean(),
                     "steady_speed_mps": steady["speed_mps"].mean(), "seeds": len(args.seeds),
                     "duration_s": args.duration})
    summary = pd.DataFrame(rows)
    atomic_write_text(out / "warmup_convergence_summary.csv", summary.to_csv(index=False, float_format="%.2f"))
    fig_warmup_convergence(table, default_config()["warmup_s"], [out / "fig_warmup_convergence.png"])
    print(summary.to_string(index=False))


if __name__ == "__main__":
    main()
