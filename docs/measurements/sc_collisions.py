"""Who hits whom when a DAROM-GRU with its safety controller collides (issue 23: the quick table's
Easy/Medium rows collide in 37-40 % of their episodes although the controller vetoes unsafe actions).

    PYTHONPATH=. OMP_NUM_THREADS=1 python docs/measurements/sc_collisions.py [--runs runs] > docs/measurements/sc_collisions.txt

Replays the quick preset's table episodes (10 held-out episodes x evaluation seeds 0 1 2, the paper's
protocol) of DAROM-GRU on every difficulty and of DAROM-GRU w/o SC on Hard, from the quick runs under
``--runs`` (their cached runs; the same episodes as ``figures/table_main_results.md``), and reports
for each row the collisions by the ego's role in SUMO's collision record (``info["collision"]``:
"collider" when the ego ran into another car, "victim" when another car ran into it) with the median
speeds of the ego and its partner at the collision.
"""
from __future__ import annotations

import argparse
import tempfile

import pandas as pd

from darom.experiments.evaluation import evaluate
from darom.experiments.presets import get_preset
from darom.experiments.runs import resolve_config, run_dir_for

ROWS = [("darom-gru", "easy"), ("darom-gru", "medium"), ("darom-gru", "hard"), ("darom-gru-nosc", "hard")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", default="runs")
    args = p.parse_args()
    preset = get_preset("quick")
    print("| method | difficulty | episodes | collisions | ego collider | ego victim | ego speed (m/s) | "
          "partner speed (m/s) | model env steps |")
    print("|---|---|---|---|---|---|---|---|---|")
    for method, difficulty in ROWS:
        run = run_dir_for(resolve_config(method, difficulty, 0, "quick"), args.runs)
        with tempfile.TemporaryDirectory() as out:
            s = evaluate(method, difficulty, None, preset["table_episodes"], [0, 1, 2], str(run), out=out)
            e = pd.read_csv(f"{out}/episodes.csv")
        c = e[e["outcome"] == "collision"]
        roles = c["collision_role"].value_counts()
        print(f"| {method} | {difficulty} | {len(e)} | {len(c)} | {roles.get('collider', 0)} | "
              f"{roles.get('victim', 0)} | {c['collision_ego_speed'].median():.1f} | "
              f"{c['collision_partner_speed'].median():.1f} | {s['model_env_steps']} |", flush=True)


if __name__ == "__main__":
    main()
