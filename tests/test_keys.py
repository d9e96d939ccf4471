"""Complete keys (darom.experiments.keys, issue 34 item 1): every input that decides a result changes the
key of a run and of a chunk, what does not decide one leaves it alone, and a mismatch is one line naming
what differs. Fast: configs, hashes and plans only (no SUMO, no training)."""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from darom.experiments import keys
from darom.experiments.archive import chunk_key, identity
from darom.experiments.runs import resolve_config, run_dir_for, run_key

ROOT = Path(__file__).resolve().parents[1]


def _run(overrides=None, preset="smoke"):
    config = resolve_config("darom-gru", "hard", 0, preset, overrides=overrides)
    return config, run_key(config), run_dir_for(config, "runs")


def _identity(method="mpc", env=None, run=None):
    from darom.experiments.runs import resolved_env

    job = {"method": method, "difficulty": "hard", "profile": "uniform", "env_config": resolved_env(env or {})[0],
           "run": run, "eval_seed": 0, "a": 0, "b": 2, "episode_seeds": [1_000_003, 1_000_004]}
    return identity(job, "runs")


def _chunk(method="mpc", env=None, run=None):
    return chunk_key(_identity(method, env, run))


@pytest.fixture
def copy_of_package(tmp_path, monkeypatch):
    """darom/ (code and data) copied; the key's hashes read the copy."""
    shutil.copytree(ROOT / "darom", tmp_path / "darom", symlinks=False,
                    ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(keys, "PACKAGE", tmp_path / "darom")
    keys._hashes.cache_clear()
    yield tmp_path / "darom"
    keys._hashes.cache_clear()


def test_the_run_config_holds_every_env_default_and_the_safety_settings():
    from darom.agents.safety import SafetyConfig
    from darom.scenario.config import default_config

    config, _, _ = _run()
    assert set(config["env"]) == set(default_config()) - {"warm_state_split"}  # the split is the code's to say
    assert config["env"]["reward"]["step_cost"] == 0.3 and config["env"]["speed_limit"] == 60.0
    assert config["env"]["obs_radius"] == 50.0 and config["env"]["ego_time_limit_s"] == 30.0  # smoke's
    assert config["safety"] == {k: getattr(SafetyConfig(), k) for k in config["safety"]}
    assert resolve_config("darom-gru-nosc", "hard", 0, "smoke")["safety"] is None


@pytest.mark.parametrize("override, named", [
    ({"env.reward": {"step_cost": 0.31}}, "env.reward.step_cost (0.3 -> 0.31)"),
    ({"env.speed_limit": 30.0}, "env.speed_limit (60.0 -> 30.0)"),
    ({"env.obs_radius": 40.0}, "env.obs_radius (50.0 -> 40.0)"),
    ({"env.ego_depart_speed": 5.0}, "env.ego_depart_speed (10.0 -> 5.0)"),
    ({"sac.batch_size": 64}, "sac.batch_size (32 -> 64)"),
])
def test_a_config_key_changes_the_run_key_and_folder_and_is_named(override, named):
    old, old_key, old_dir = _run()
    new, new_key, new_dir = _run(override)
    assert new_key["config"] != old_key["config"] and new_dir != old_dir
    assert keys.differs(old_key, new_key, old_config=old, new_config=new) == f"config differs in {named}"


def test_a_default_the_preset_never_names_changes_the_key(monkeypatch):
    """The bug of issue 34: the key held only what a preset names, so a changed default reused stale work."""
    from darom.scenario import reward

    _, before, folder = _run()
    monkeypatch.setitem(reward.DEFAULT_REWARD_PARAMS, "step_cost", 0.31)
    new, after, new_folder = _run()
    assert after["config"] != before["config"] and new_folder != folder
    assert keys.config_changes(_run()[0], new) == ""  # both resolved under the patched default
    from darom.agents import safety

    @dataclass(frozen=True)
    class Wider(safety.SafetyConfig):
        g_min: float = 12.0

    monkeypatch.setattr(safety, "SafetyConfig", Wider)
    assert run_key(resolve_config("darom-gru", "hard", 0, "smoke"))["config"] != after["config"]


def test_the_mpc_settings_key_an_mpc_chunk(monkeypatch):
    from darom.agents import mpc_config
    from darom.experiments.evaluation import evaluation_key

    before = _chunk()
    key = evaluation_key("mpc", "hard", "uniform", 2, [0], [None], env_config={})
    assert json.loads(json.dumps(key)) == key  # a stored key (JSON: no tuples) equals today's, so it is reused

    @dataclass(frozen=True)
    class Longer(mpc_config.MPCConfig):
        horizon: int = 12

    monkeypatch.setattr(mpc_config, "MPCConfig", Longer)
    assert _chunk()["config"] != before["config"]
    assert _chunk(env={"reward": {"gap_gain": 9.0}})["config"] != _chunk()["config"]


def test_the_preset_name_and_speed_only_keys_leave_the_key_alone(monkeypatch):
    import copy

    from darom.experiments.presets import PRESETS

    config, key, folder = _run()
    monkeypatch.setitem(PRESETS, "smoke-copy", copy.deepcopy(PRESETS["smoke"]))
    twin, twin_key, twin_folder = _run(preset="smoke-copy")
    assert twin_key == key and twin_folder != folder  # another folder (as before), the same result: linked
    for speed in ({"env.backend": "traci"}, {"env.warm_state_cache": False}, {"env.render_px_per_m": 4.0}):
        _, k, d = _run(speed)
        assert k == key and d == folder, speed


def test_data_code_and_versions_change_the_key_and_the_line_names_them(copy_of_package, monkeypatch):
    config, key, _ = _run()
    chunk = _chunk()
    demand = copy_of_package / "data" / "ngsim_us101_demand.json"
    demand.write_text(demand.read_text().replace("}", " }", 1))
    keys._hashes.cache_clear()
    assert keys.differs(key, run_key(config)) == "data differs in darom/data/ngsim_us101_demand.json"
    assert keys.differs(chunk, _chunk()) == "data differs in darom/data/ngsim_us101_demand.json"
    net = copy_of_package / "scenario" / "network" / "onramp.net.xml"
    net.write_text(net.read_text() + "\n")
    keys._hashes.cache_clear()
    assert "darom/scenario/network/onramp.net.xml" in keys.differs(key, run_key(config))
    shutil.copy2(ROOT / "darom" / "data" / "ngsim_us101_demand.json", demand)
    shutil.copy2(ROOT / "darom" / "scenario" / "network" / "onramp.net.xml", net)
    for module in ("scenario/reward.py", "agents/safety.py", "agents/encoders.py", "experiments/sac_run.py",
                   "delay/channel.py"):
        path = copy_of_package / module
        path.write_text(path.read_text() + "\n# edited\n")
        keys._hashes.cache_clear()
        assert keys.differs(key, run_key(config)) == f"code differs in darom/{module}", module
        shutil.copy2(ROOT / "darom" / module, path)
    # an MPC chunk reads the MPC, a training run does not; a learned method's chunk reads its run's training code
    mpc = copy_of_package / "agents" / "mpc.py"
    mpc.write_text(mpc.read_text() + "\n# edited\n")
    keys._hashes.cache_clear()
    assert keys.differs(key, run_key(config)) is None
    assert keys.differs(chunk, _chunk()) == "code differs in darom/agents/mpc.py"
    shutil.copy2(ROOT / "darom" / "agents" / "mpc.py", mpc)
    assert "darom/experiments/sac_run.py" in keys.code_fingerprint("eval", learned=True)
    assert "darom/experiments/sac_run.py" not in keys.code_fingerprint("eval", learned=False)
    # the modules that only keep files, plan work or report results decide no result
    for module in ("results/tables.py", "cli/commands.py", "experiments/plan.py", "experiments/grid.py",
                   "experiments/progress.py", "locks.py", "experiments/executors.py", "bench/__init__.py"):
        path = copy_of_package / module
        path.write_text(path.read_text() + "\n# edited\n")
    keys._hashes.cache_clear()
    assert run_key(config) == key and _chunk() == chunk
    monkeypatch.setattr(keys, "versions", lambda: {**key["versions"], "torch": "9.9"})
    assert keys.differs(key, run_key(config)) == f"versions differ: torch {key['versions']['torch']} -> 9.9"


def test_a_key_without_its_parts_is_the_legacy_line():
    _, key, _ = _run()
    assert keys.differs(None, key, 2) == ("archived before complete keys (format 2): env config, data, code "
                                          "and versions not recorded")
    assert keys.differs(key, key) is None


def _fake_done_run(out, config, key):
    run_dir = run_dir_for(config, out)
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(config))
    (run_dir / "done.json").write_text(json.dumps({"finished": "now", "key": key, "format": 2}))
    return run_dir


def test_a_finished_run_of_another_code_is_retrained_with_one_line(tmp_path):
    from darom.experiments.plan import plan

    config, key, _ = _run()
    run_dir = _fake_done_run(tmp_path, config, key)
    same = plan("ablation", "smoke", out=tmp_path, methods=["darom-gru"])
    assert same.cached_trainings == ["train darom-gru/hard/s0"] and same.notes == []
    (run_dir / "done.json").write_text(json.dumps({"key": {**key, "code": {**key["code"],
                                                                           "darom/agents/safety.py": "0"}}}))
    p = plan("ablation", "smoke", out=tmp_path, methods=["darom-gru"])
    assert [t.id for t in p.trainings] == ["train darom-gru/hard/s0"] and p.cached_trainings == []
    assert p.notes == [f"run darom-gru/hard/{run_dir.name}: code differs in darom/agents/safety.py; retraining"]
    # a run of another config (a changed reward constant) is named from its sibling
    other = plan("ablation", "smoke", out=tmp_path, methods=["darom-gru"], overrides={"env.reward": {"step_cost": 0.31}})
    (new_dir,) = {Path(t.job["run_dir"]) for t in other.trainings}
    assert other.notes[0].startswith(f"run darom-gru/hard/{new_dir.name}: config differs in env.reward.step_cost "
                                     f"(0.3 -> 0.31); code differs in darom/agents/safety.py; retraining")


def _legacy_only(tmp_path: Path) -> Path:
    """The committed laptop archive's records from before complete keys (chunk format 2, a ``done.json``
    without a key): the campaign's new entries sit beside them and would be restored."""
    import json
    import shutil

    archive = tmp_path / "laptop-episodes"
    shutil.copytree(ROOT / "figures" / "laptop-episodes", archive)
    for f in archive.glob("*.json"):
        if json.loads(f.read_text())["identity"].get("format") != 2:
            f.unlink()
    for done in archive.glob("runs/*/*/s*-*/done.json"):
        if "key" in json.loads(done.read_text()):
            shutil.rmtree(done.parent)
    return archive


def test_the_committed_archive_is_refused_by_default_and_used_only_when_accepted(tmp_path):
    from darom.experiments.plan import plan
    from darom.results.tables import protocol_note, summaries_frame

    archive = _legacy_only(tmp_path)
    legacy = "archived before complete keys (format 2): env config, data, code and versions not recorded"
    refused = plan("ablation", "laptop", out="/nonexistent/runs", archive=archive, methods=["darom-gru"],
                   accept_archived=False)
    assert refused.to_restore == [] and refused.archived == [] and len(refused.trainings) == 3
    assert refused.notes[-1] == (f"darom-gru/hard/uniform: archived episodes refused, {legacy}; playing them "
                                 f"again (--accept-archived uses them, noted under the table)")
    assert refused.notes[0].startswith("run darom-gru/hard/s0-") and "archived record refused, archived before " \
        "complete keys (format 1)" in refused.notes[0]
    accepted = plan("ablation", "laptop", out="/nonexistent/runs", archive=archive, methods=["darom-gru"],
                    accept_archived=True)
    assert accepted.trainings == [] and len(accepted.archived) == 3 and len(accepted.to_restore) == 3
    (row,) = accepted.rows
    assert row.note == f"archived at an unknown commit, {legacy}" and row.key["archived"] == row.note
    assert all(j["accepted"] for j in accepted.to_restore)
    from darom.results.tables import HEADERS

    frame = summaries_frame([{"method": "darom-gru", "label": "DAROM-GRU", "difficulty": "hard",
                              "protocol": "independent training seeds", "n_seeds": 3, "n_episodes": 34,
                              "archived_note": row.note, **{m: {"mean": 1.0, "ci95": 0.0} for m in HEADERS}}])
    assert f"Some rows are {row.note}" in protocol_note(frame)


def test_one_grid_resolves_its_preset_once(tmp_path, monkeypatch):
    from darom.experiments import presets
    from darom.experiments.plan import plan

    calls = []
    real = presets.apply_overrides
    monkeypatch.setattr(presets, "apply_overrides", lambda *a: calls.append(a) or real(*a))
    p = plan("main,ablation,profiles", "smoke", out=tmp_path, overrides={"timesteps": 120})
    assert len(calls) == 1 and len(p.trainings) > 20
    assert {t.job["config"]["timesteps"] for t in p.trainings} == {120}


def test_the_selection_rule_keys_a_learned_chunk_and_no_training_run(copy_of_package, monkeypatch):
    """Issue 35 item 2: the rule that picks the played checkpoint (``selection.py``, applied by ``played.py``)
    is an evaluation's: editing it changes a learned chunk's key (code and identity), never a run's nor an
    MPC chunk's (:data:`darom.experiments.keys.SELECTION_CODE`)."""
    from darom.experiments import selection

    config, key, run = _run()
    learned, mpc = _chunk("darom-gru", run=str(run)), _chunk()
    for module in ("experiments/selection.py", "experiments/played.py"):
        path = copy_of_package / module
        path.write_text(path.read_text() + "\n# edited\n")
        keys._hashes.cache_clear()
        assert keys.differs(key, run_key(config)) is None, module  # the training run is not stale
        assert keys.differs(mpc, _chunk()) is None, module
        assert keys.differs(learned, _chunk("darom-gru", run=str(run))) == f"code differs in darom/{module}"
        shutil.copy2(ROOT / "darom" / module, path)
    keys._hashes.cache_clear()
    other = next(r for r in selection.RULES if r != selection.DEFAULT_RULE)
    ident = _identity("darom-gru", run=str(run))
    assert ident["selection_rule"] == selection.DEFAULT_RULE
    monkeypatch.setattr(selection, "DEFAULT_RULE", other)  # a new rule: another chunk, the same run key
    assert _identity("darom-gru", run=str(run))["selection_rule"] == other and run_key(config) == key
    assert "selection_rule" not in _identity("mpc")
