"""``python -m darom bench train``: stock SB3 SAC against the fast trainer, per encoder.

For each Delay-Aware Encoder (none, mlp, gru, transformer) and each batch
size (the paper's 512 and the quick preset's), one process trains, one after
the other and from the same initial weights, stock SB3 SAC (SB3's own
``SAC.train``; ``sac.trainer = "sb3"``) and :class:`darom.agents.fast_sac.FastSAC`
(``"fast"``), one gradient step per env step, learning rate 3e-5, one torch
thread, and reports env steps per second of each and their ratio
``speedup = fast / stock``. Both use the encoders of :mod:`darom.agents.encoders`
(the zero-skipping GRU cell loop was the fastest CPU kernel measured, so the
fast side keeps it). ``max_param_diff`` is the largest absolute difference of
any policy parameter after 5 gradient steps of both from the same weights,
batches and random draws (``max_param_rel_diff``: over the tensor's largest
|θ|): float32 rounding, not a different algorithm. Adam's step
lr·m/(√v + ε) is ±lr wherever a gradient is far above ε = 1e-8, so a gradient
that is zero in exact arithmetic but float32 noise in both trainers can give
a difference of order lr (3e-5) in one element.

``speedup`` is the ratio of wall-clock speeds, ``cpu_speedup`` that of speeds
per CPU second of this process (less disturbed when other jobs share the
machine); the trainers are timed in alternating rounds.

The environment is a dummy whose flat state x_t = (o_t, u_t, ω_t)
(134 values, Ω_max = 20) looks like a real one where the encoders care: a
random number of neighbour rows then all-zero padding rows, and ω_t from the
real delay process, i.e. the delay layer's own channel
(:class:`darom.delay.channel.DelayChannel`) fed with d_t from the training
profile (uniform U{0..20}): ω_t is the age of the freshest arrived state,
mean about 4.4 steps, not U{0..20} (mean 10). u_t is zero for i >= ω_t. The
env costs next to nothing, so the figures are the learner's cost.

The limit (:mod:`darom.bench.limit`): per trainer, ``train()`` alone is timed
(``updates_per_s``), the matrix FLOPs of one gradient step are counted with
``torch.utils.flop_counter.FlopCounterMode`` (``gflop_per_update``) and every
matrix product of that step is timed alone at its own shape on this thread
(``limit_gflops_per_s``, measured in the same run); ``fraction_of_limit`` is
the achieved rate over it. :func:`limit_table` prints these as a table
(``scripts/gpu_check.sh`` does, on a GPU).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from darom import spec
from darom.delay.channel import DelayChannel
from darom.delay.layout import AugmentedLayout
from darom.delay.profiles import delay_streams
from darom.delay.specs import draw_delay, make_profile

BENCH_ENCODERS: tuple[str, ...] = ("none", "mlp", "gru", "transformer")
BATCH_SIZES: tuple[int, ...] = (512, 128)  # paper, quick preset
MAX_DELAY: int = 20  # Ω_max (steps)
EPISODE_STEPS: int = 200


class DummyAugmentedEnv(gym.Env):
    """Cheap env emitting plausible flat augmented states x_t of ``layout`` (reward 0).

    ω_t comes from the delay layer's channel fed with d_t of ``profile``.

    :param layout: layout of x_t (view, Ω_max, o_t shape)
    :param seed: seed of the state generator and the delays
    :param profile: delay profile of d_t (a name of ``darom.delay.PROFILES``)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, layout: AugmentedLayout, seed: int = 0, profile: str = "uniform") -> None:
        self.layout = layout
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (layout.size,), dtype=np.float32)
        self.action_space = gym.spaces.Box(spec.ACTION_LOW, spec.ACTION_HIGH, dtype=np.float32)
        self._profile = make_profile(profile, layout.max_delay)
        self._seed(seed)

    def _seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._delay_rng = delay_streams(seed, 1)[0]
        self._profile.reset(self._delay_rng)
        self._channel = DelayChannel(self.layout.max_delay)
        self._channel.reset(np.zeros(0))
        self._t = 0

    def _state(self, omega: int) -> np.ndarray:
        lay, rng = self.layout, self._rng
        o = rng.normal(size=lay.obs_shape).astype(np.float32)
        o[1 + int(rng.integers(0, spec.N_NEIGHBOURS + 1)):] = 0.0  # padding rows
        u = rng.uniform(-5, 5, (lay.buffer_len, lay.action_dim)).astype(np.float32)
        u[omega:] = 0.0
        return lay.join(o, u if lay.has_actions else None, float(omega) if lay.has_delay else None)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._seed(seed)
        self._channel.reset(np.zeros(0))
        self._t = 0
        return self._state(0), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._t += 1
        packet = self._channel.step(np.zeros(0), draw_delay(self._profile, self._delay_rng, self.layout.max_delay))
        omega = self._channel.t - packet.index
        return self._state(omega), 0.0, False, self._t >= EPISODE_STEPS, {"omega": omega}


def _model(trainer: str, encoder: str, batch_size: int, buffer_size: int, learning_starts: int,
           seed: int, device: str, fast_options: dict[str, bool] | None = None) -> Any:
    from darom.agents.encoders import policy_kwargs_for
    from darom.agents.fast_sac import sac_class

    layout = AugmentedLayout(spec.OBS_SHAPE, 2, MAX_DELAY, "full")
    extra = {"fast_options": fast_options} if fast_options else {}
    return sac_class(trainer)("MlpPolicy", DummyAugmentedEnv(layout, seed=seed), learning_rate=3e-5,
                              batch_size=batch_size, learning_starts=learning_starts,
                              buffer_size=buffer_size, seed=seed, device=device, verbose=0,
                              policy_kwargs=policy_kwargs_for(encoder, layout), **extra)


def max_param_diff(encoder: str, batch_size: int, steps: int = 5, seed: int = 0,
                   device: str = "cpu") -> tuple[float, float]:
    """Largest |θ_fast - θ_stock| over all policy parameters after ``steps`` gradient
    steps of both trainers from the same weights, replay buffer and random draws.

    :return: (largest absolute difference, largest difference over the tensor's max |θ|)
    """
    import torch
    from stable_baselines3.common.logger import configure

    stock = _model("sb3", encoder, batch_size, 1_000, max(batch_size, 100), seed, device)
    stock.learn(max(batch_size, 100))  # fills the buffer; no update yet
    fast = _model("fast", encoder, batch_size, 1_000, max(batch_size, 100), seed, device)
    fast.set_parameters(stock.get_parameters(), exact_match=True)
    fast.replay_buffer = stock.replay_buffer
    fast.set_logger(configure(None, [""]))
    for model in (stock, fast):
        torch.manual_seed(seed + 1), np.random.seed(seed + 1)
        model.train(steps, batch_size)
    a, b = stock.policy.state_dict(), fast.policy.state_dict()
    diffs = {k: float((a[k] - b[k]).abs().max()) for k in a}
    return max(diffs.values()), max(d / max(float(a[k].abs().max()), 1e-12) for k, d in diffs.items())


def steps_per_second(models: dict[str, Any], steps: int, learning_starts: int = 100,
                     rounds: int = 3, device: str = "cpu") -> dict[str, tuple[float, float]]:
    """Env steps/s of each SAC model, timed in alternating rounds so that a load change on
    a shared machine hits all models alike (after a warm-up of learning_starts + 10 steps).

    :param models: name -> SB3 model (one gradient step per env step)
    :param steps: timed env steps per model N (split over the rounds)
    :param learning_starts: untimed steps before learning starts
    :param rounds: alternating rounds
    :param device: torch device (synchronized around each timing)
    :return: name -> (steps per wall-clock second, steps per CPU second of this process)
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    for model in models.values():
        model.learn(learning_starts + 10)  # fill the buffer, first updates
    wall = dict.fromkeys(models, 0.0)
    cpu = dict.fromkeys(models, 0.0)
    chunks = [steps // rounds + (1 if r < steps % rounds else 0) for r in range(rounds)]
    for chunk in (c for c in chunks if c):
        for name, model in models.items():
            _sync(device)
            w, c = time.perf_counter(), time.process_time()
            model.learn(chunk, reset_num_timesteps=False)
            _sync(device)
            wall[name] += time.perf_counter() - w
            cpu[name] += time.process_time() - c
    return {name: (steps / wall[name], steps / cpu[name]) for name in models}


def update_seconds(models: dict[str, Any], batch_size: int, updates: int = 20, rounds: int = 3,
                   device: str = "cpu") -> dict[str, float]:
    """Seconds of one gradient step (``model.train(updates, batch_size)`` alone, no env step) of each
    model: the fastest of ``rounds`` alternating rounds (another job on the machine only slows a round).

    :param models: name -> SB3 model with a filled replay buffer and a logger
    :param batch_size: transitions per batch
    :param updates: gradient steps per round
    :param rounds: alternating rounds
    :param device: torch device (synchronized around each timing)
    """
    if updates < 1:
        raise ValueError(f"updates must be >= 1, got {updates}")
    best = dict.fromkeys(models, float("inf"))
    for _ in range(rounds):
        for name, model in models.items():
            _sync(device)
            start = time.perf_counter()
            model.train(updates, batch_size)
            _sync(device)
            best[name] = min(best[name], (time.perf_counter() - start) / updates)
    return best


def update_limit(model: Any, batch_size: int, seconds: float, device: str = "cpu") -> dict[str, float]:
    """Counted matrix GFLOP of one gradient step of ``model``, the rate it achieves in ``seconds``,
    the device's matrix rate at the step's own shapes (its products timed alone there, one torch
    thread on a CPU), and ``fraction_of_limit`` (:mod:`darom.bench.limit`).

    :param model: SB3 model with a filled replay buffer and a logger
    :param batch_size: transitions per batch
    :param seconds: measured seconds of one gradient step (:func:`update_seconds`)
    :param device: torch device
    """
    from darom.bench.limit import limit_figures, record_matmuls

    record = record_matmuls(lambda: model.train(1, batch_size))
    return limit_figures(record, seconds, device=device)


def _sync(device: str) -> None:
    import torch

    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Stock and fast SAC env steps/s per encoder and batch size, on one torch thread.

    :param args: ``steps`` (timed env steps per measurement, default 300), ``seed``,
        ``device`` (cpu or cuda); optional ``encoders`` (list), ``batch_sizes`` (512, 128),
        ``learning_starts`` (100), ``equal_steps`` (5), ``ablate`` (also time the fast trainer
        with each of :data:`darom.agents.fast_sac.FAST_OPTIONS` flipped alone from its default:
        ``<option>_on_speedup`` / ``<option>_off_speedup`` against stock, in env steps, and
        ``..._update_speedup`` against the fast trainer in gradient steps), ``updates``
        (gradient steps per timing round of ``train()`` alone, default 20)

    Per trainer (``stock_`` / ``fast_``) a row also carries ``updates_per_s`` (gradient steps
    of ``train()`` alone, the best of 3 alternating rounds), ``gflop_per_update`` (matrix FLOPs
    of one step, counted by ``FlopCounterMode``), ``achieved_gflops_per_s``,
    ``limit_gflops_per_s`` (this thread's matrix rate at the step's own products, measured in
    the same run) and ``fraction_of_limit`` (:mod:`darom.bench.limit`).
    """
    import torch

    from darom.agents.fast_sac import FAST_OPTIONS, check_device

    steps = int(getattr(args, "steps", None) or 300)
    seed = int(getattr(args, "seed", 0) or 0)
    device = check_device(getattr(args, "device", None) or "cpu", allow_auto=False)
    encoders = list(getattr(args, "encoders", None) or BENCH_ENCODERS)
    batch_sizes = [int(b) for b in (getattr(args, "batch_sizes", None) or BATCH_SIZES)]
    learning_starts = int(getattr(args, "learning_starts", 100))
    equal_steps = int(getattr(args, "equal_steps", 5))
    ablate = bool(getattr(args, "ablate", False))
    updates = int(getattr(args, "updates", None) or 20)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out: dict[str, Any] = {"steps": steps, "device": device, "torch_threads": 1, "batch_sizes": batch_sizes,
                           "obs_size": AugmentedLayout(spec.OBS_SHAPE, 2, MAX_DELAY, "full").size}
    if device == "cuda":
        out["gpu"] = torch.cuda.get_device_name(0)
    try:
        for batch in batch_sizes:
            rows = {}
            for enc in encoders:
                models = {t: _model(t, enc, batch, max(10_000, learning_starts + steps + 20), learning_starts,
                                    seed, device) for t in ("sb3", "fast")}
                if ablate:  # each idea flipped alone from its default on this device
                    for option in FAST_OPTIONS:
                        flipped = not models["fast"]._option(option)
                        models[f"fast_{option}_{'on' if flipped else 'off'}"] = _model(
                            "fast", enc, batch, max(10_000, learning_starts + steps + 20), learning_starts,
                            seed, device, {option: flipped})
                speed = steps_per_second(models, steps, learning_starts, device=device)
                (stock, stock_cpu), (fast, fast_cpu) = speed["sb3"], speed["fast"]
                rows[enc] = {"stock_steps_per_s": round(stock, 2), "fast_steps_per_s": round(fast, 2),
                             "speedup": round(fast / stock, 3),
                             "stock_steps_per_cpu_s": round(stock_cpu, 2), "fast_steps_per_cpu_s": round(fast_cpu, 2),
                             "cpu_speedup": round(fast_cpu / stock_cpu, 3)}
                rows[enc]["max_param_diff"], rows[enc]["max_param_rel_diff"] = max_param_diff(
                    enc, batch, equal_steps, seed, device)
                for name, (w, c) in speed.items():
                    if name.startswith("fast_") and name != "fast":
                        rows[enc][f"{name}_speedup"] = round(w / stock, 3)
                        rows[enc][f"{name}_cpu_speedup"] = round(c / stock_cpu, 3)
                seconds = update_seconds(models, batch, updates, device=device)
                for name, label in (("sb3", "stock"), ("fast", "fast")):
                    rows[enc][f"{label}_updates_per_s"] = round(1 / seconds[name], 2)
                    for key, value in update_limit(models[name], batch, seconds[name], device).items():
                        rows[enc][f"{label}_{key}"] = value
                rows[enc]["update_speedup"] = round(seconds["sb3"] / seconds["fast"], 3)
                for name in seconds:
                    if name.startswith("fast_"):
                        rows[enc][f"{name}_update_speedup"] = round(seconds["fast"] / seconds[name], 3)
                        rows[enc][f"{name}_updates_per_s"] = round(1 / seconds[name], 2)
            out[f"batch_{batch}"] = rows
    finally:
        torch.set_num_threads(threads)
    return out


def limit_table(out: dict[str, Any]) -> str:
    """A Markdown table of a ``bench()`` result: per batch size and encoder, updates/s of stock and
    fast, the update speed-up, and per trainer GFLOP per update, achieved and limit GFLOP/s and
    ``fraction_of_limit``.

    :param out: the dict :func:`bench` returns (or its ``--json`` line, parsed)
    """
    lines = ["| batch | encoder | updates/s stock → fast | speed-up | GFLOP/update stock, fast "
             "| achieved GFLOP/s stock, fast | limit GFLOP/s stock, fast | fraction_of_limit stock → fast |",
             "|---|---|---|---|---|---|---|---|"]
    for batch in out.get("batch_sizes", []):
        for enc, row in out.get(f"batch_{batch}", {}).items():
            if "fast_fraction_of_limit" not in row:
                continue
            pair = [(row[f"stock_{k}"], row[f"fast_{k}"]) for k in
                    ("updates_per_s", "gflop_per_update", "achieved_gflops_per_s", "limit_gflops_per_s",
                     "fraction_of_limit")]
            lines.append(f"| {batch} | {enc} | {pair[0][0]} → {pair[0][1]} | {row['update_speedup']}× "
                         f"| {pair[1][0]}, {pair[1][1]} | {pair[2][0]}, {pair[2][1]} | {pair[3][0]}, {pair[3][1]} "
                         f"| {pair[4][0]:.0%} → **{pair[4][1]:.0%}** |")
    return "\n".join(lines)
