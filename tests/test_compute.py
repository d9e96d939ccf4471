"""The compute per run and per interim of the campaign (darom.experiments.compute, written by settle)."""
import pandas as pd

from darom.experiments.compute import TRAINING_COLUMNS, interim_compute, interim_of, training_compute


def _run(method, seed, keyed=True, preset="laptop", difficulty="hard", wall=3600.0, complete=True):
    return {"method": method, "difficulty": difficulty, "seed": seed, "road": "paper", "preset": preset,
            "env_steps": 20_000, "run": f"runs/{method}/{difficulty}/s{seed}-abc", "wall_s": wall, "cpu_s": wall / 2,
            "sittings": 1, "steps_per_wall_s": 20_000 / wall, "complete": complete, "keyed": keyed}


def test_a_seed_belongs_to_the_first_interim_whose_n_exceeds_it():
    assert [interim_of(s, (5, 10)) for s in (0, 4, 5, 9, 10)] == [1, 1, 2, 2, None]


def test_each_interim_sums_only_the_presets_keyed_hard_runs_per_row():
    rows = [_run("darom-gru", s) for s in range(7)] + [_run("no-encoder", 0, complete=False)]
    rows += [_run("darom-gru", 7, keyed=False),  # a carried run, trained before complete keys
             _run("darom-gru", 8, preset="quick"), _run("darom-gru", 1, difficulty="easy")]
    got = interim_compute(pd.DataFrame(rows, columns=TRAINING_COLUMNS), "laptop", (5, 10)).set_index(["interim", "method"])
    assert got.loc[(1, "darom-gru"), "seeds"] == "0 1 2 3 4" and got.loc[(1, "darom-gru"), "wall_h"] == 5.0
    assert got.loc[(2, "darom-gru"), "runs"] == 2 and got.loc[(2, "darom-gru"), "n"] == 10
    assert got.loc[(1, "all rows"), "runs"] == 6 and got.loc[(1, "all rows"), "complete"] == 5
    assert got.loc[(1, "all rows"), "cpu_h"] == 3.0 and got.loc[(2, "all rows"), "env_steps"] == 40_000
    assert len(got) == 5  # darom-gru x 2 interims, no-encoder x 1, all rows x 2


def test_a_run_in_two_folders_is_counted_once(tmp_path):
    import json

    for folder in ("runs", "archive/runs"):
        run = tmp_path / folder / "darom-gru" / "hard" / "s0-abc"
        run.mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"method": {"name": "darom-gru"}, "difficulty": "hard",
                                                     "seed": 0, "env": {"road": "paper"}, "preset": "laptop"}))
        (run / "done.json").write_text(json.dumps({"num_timesteps": 100, "key": {"code": {}}}))
    got = training_compute([tmp_path / "runs", tmp_path / "archive" / "runs", tmp_path / "missing"])
    assert len(got) == 1 and bool(got["keyed"].iloc[0]) and got["run"].iloc[0].startswith(str(tmp_path / "runs"))


def test_a_run_measured_before_and_gone_since_keeps_its_row(tmp_path):
    known = pd.DataFrame([_run("no-encoder", 0), _run("darom-gru", 1)], columns=TRAINING_COLUMNS)
    got = training_compute([tmp_path / "runs"], known=known)  # neither run is on this machine any more
    assert list(got["method"]) == ["no-encoder", "darom-gru"]
