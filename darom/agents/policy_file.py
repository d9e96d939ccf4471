"""Policy files: the deterministic actor a table plays, small, exact and without pickle.

A *policy folder* holds what SAC's ``predict(x_t, deterministic=True)`` needs, and nothing else
(no optimizer, no critics, no replay buffer, no pickled Python objects):

``actor.safetensors``
    the state dict of SB3 SAC's actor π_θ (the Delay-Aware Encoder or SB3's flatten extractor in
    front, the latent MLP, the mean head μ_θ and the log σ head), float32 exactly as trained, in the
    ``safetensors`` format (a JSON header and raw tensors: nothing in it can run code).
``policy.json``
    what rebuilds that actor (:data:`POLICY_FORMAT`): the method, the encoder by its name in
    :data:`darom.agents.encoders.ENCODERS` with its kwargs (the augmented-state layout of x_t =
    (o_t, u_t, ω_t): view, Ω_max, o_t's shape, a_t's dimension), ``net_arch`` and the other actor
    settings, the observation and action spaces, the sha256 of the weights, the training run it
    comes from (folder name, config hash, the whole config), the env steps of its checkpoint, and
    the SB3 / torch / darom versions it was written with.

A DAROM-GRU actor (full view, Ω_max = 20, the size of every preset) is 828,752 bytes (0.83 MB,
``actor.safetensors``; ``policy.json`` a few kB with its run's config), against 11.6 MB for the SB3
model zip of a laptop run; MLP 0.76 MB, Transformer 0.49 MB, No Encoder 0.41 MB. :func:`load_policy` (also
``darom.load_policy``) rebuilds the actor from those two files; its actions are bit-identical to
``SAC.load(zip).predict(x_t, deterministic=True)`` (same modules, same float32 weights, the same
squash and rescale, :func:`deterministic_action`), which is what lets
``python -m darom archive verify`` replay archived episodes exactly.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

POLICY_FORMAT = 1
WEIGHTS_FILE = "actor.safetensors"
SPEC_FILE = "policy.json"


def deterministic_action(actor: Any, observation: Any, obs_shape: tuple[int, ...], low: np.ndarray,
                         high: np.ndarray) -> tuple[np.ndarray, bool]:
    """SAC's deterministic action a_t = low + (tanh(μ_θ(x_t)) + 1)/2 · (high − low), as SB3's
    ``predict(x_t, deterministic=True)`` computes it (the one place of this rule).

    :param actor: an SB3 SAC ``Actor`` in eval mode
    :param observation: one x_t of shape ``obs_shape``, or a batch of them
    :param obs_shape: the shape of one x_t
    :param low: the action space's lower bounds (float32)
    :param high: its upper bounds (float32)
    :return: (actions, whether ``observation`` was a single x_t)
    """
    import torch

    obs = np.asarray(observation, dtype=np.float32)
    single = obs.shape == tuple(obs_shape)
    with torch.no_grad():
        squashed = actor(torch.as_tensor(obs.reshape(-1, *obs_shape)), deterministic=True).numpy()
    action = np.clip(low + 0.5 * (squashed + 1.0) * (high - low), low, high)
    return (action[0] if single else action), single


class ActorPolicy:
    """A deterministic SAC actor with SB3's ``predict`` signature (the state is always ``None``).

    :param actor: an SB3 SAC ``Actor``
    :param observation_space: the Box of x_t
    :param action_space: the Box of a_t
    """

    def __init__(self, actor: Any, observation_space: Any, action_space: Any) -> None:
        self.actor = actor
        actor.set_training_mode(False)
        self.observation_space, self.action_space = observation_space, action_space
        self.low = action_space.low.astype(np.float32)
        self.high = action_space.high.astype(np.float32)
        self.obs_shape = tuple(observation_space.shape)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """The deterministic action of one x_t (shape ``obs_shape``) or of a batch (``deterministic`` is
        accepted for SB3's signature; a policy file is always played deterministically)."""
        return deterministic_action(self.actor, observation, self.obs_shape, self.low, self.high)[0], None


class ShippedPolicy(ActorPolicy):
    """The actor of a policy folder (:func:`load_policy`); ``spec`` is its ``policy.json``,
    ``env_steps`` the env step of its checkpoint and ``method`` the method that trained it."""

    def __init__(self, actor: Any, observation_space: Any, action_space: Any, spec: dict[str, Any],
                 folder: Path) -> None:
        super().__init__(actor, observation_space, action_space)
        self.spec, self.folder = spec, folder
        self.method: str = spec["method"]
        self.env_steps: int | None = spec.get("env_steps")


def _encoder_name(extractor: Any) -> str:
    from darom.agents.encoders import ENCODERS

    for name, cls in ENCODERS.items():
        if type(extractor) is cls:
            return name
    raise ValueError(f"the actor's features extractor {type(extractor).__name__} is none of darom's encoders "
                     f"({', '.join(ENCODERS)}): it cannot be written as a policy file")


def _encoder_kwargs(extractor: Any) -> dict[str, Any]:
    layout = getattr(extractor, "layout", None)
    if layout is None:  # SB3's FlattenExtractor: no kwargs
        return {}
    return {"view": layout.view, "max_delay": int(layout.max_delay), "obs_shape": list(layout.obs_shape),
            "action_dim": int(layout.action_dim)}


def _space(space: Any) -> dict[str, Any]:
    spec = {"shape": list(space.shape), "dtype": str(space.dtype)}
    if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):  # bounds the rescale needs
        spec.update(low=space.low.astype(float).tolist(), high=space.high.astype(float).tolist())
    return spec


def _box(spec: dict[str, Any]) -> Any:
    import gymnasium as gym

    dtype = np.dtype(spec["dtype"])
    if "low" in spec:
        return gym.spaces.Box(np.asarray(spec["low"], dtype=dtype), np.asarray(spec["high"], dtype=dtype),
                              dtype=dtype)
    return gym.spaces.Box(-np.inf, np.inf, shape=tuple(spec["shape"]), dtype=dtype)


def actor_spec(model: Any) -> dict[str, Any]:
    """What rebuilds a SAC model's actor (the part of ``policy.json`` that the weights need).

    :param model: an SB3 ``SAC`` (or ``FastSAC``) model
    """
    actor = model.policy.actor
    extractor = actor.features_extractor
    return {"encoder": _encoder_name(extractor),
            "features_extractor": {"class": f"{type(extractor).__module__}.{type(extractor).__qualname__}",
                                   "kwargs": _encoder_kwargs(extractor)},
            "features_dim": int(actor.features_dim), "net_arch": [int(n) for n in actor.net_arch],
            "activation_fn": actor.activation_fn.__name__, "use_sde": bool(actor.use_sde),
            "log_std_init": float(actor.log_std_init), "full_std": bool(actor.full_std),
            "use_expln": bool(actor.use_expln), "clip_mean": float(actor.clip_mean),
            "normalize_images": bool(actor.normalize_images),
            "observation_space": _space(model.observation_space), "action_space": _space(model.action_space)}


def versions() -> dict[str, str]:
    """The library versions a policy file is written with (SB3, torch, safetensors, darom)."""
    import safetensors
    import stable_baselines3
    import torch

    import darom

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "safetensors": safetensors.__version__, "darom": darom.__version__}


def export_policy(model: Any, folder: str | os.PathLike, method: str, run: dict[str, Any] | None = None,
                  env_steps: int | None = None) -> Path:
    """Write a SAC model's actor as a policy folder (atomically: the whole folder appears at once).

    :param model: an SB3 ``SAC`` / ``FastSAC`` model (any device; the weights are written from the CPU)
    :param folder: the policy folder to write (replaced when it exists)
    :param method: the method's name (:data:`darom.agents.methods.METHODS`)
    :param run: the training run it comes from: ``{"name", "config_hash", "config"}``
    :param env_steps: the env step of the checkpoint (``None``: the model's ``num_timesteps``)
    :raises ValueError: an actor that is not float32, or an extractor darom does not know
    """
    from safetensors.torch import save_file

    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.policy.actor.state_dict().items()}
    odd = sorted(k for k, v in tensors.items() if v.dtype.is_floating_point and str(v.dtype) != "torch.float32")
    if odd:
        raise ValueError(f"the actor's tensors {odd} are not float32: a policy file keeps float32 weights")
    spec = {"format": POLICY_FORMAT, "method": method, **actor_spec(model),
            "env_steps": int(model.num_timesteps if env_steps is None else env_steps), "run": run,
            "versions": versions()}

    def write_weights(path: str) -> None:
        save_file(tensors, path)  # no metadata: its keys come out in a random order (the bytes would change)

    def write_spec(path: str) -> None:
        weights = Path(path).with_name(WEIGHTS_FILE)
        Path(path).write_text(json.dumps({**spec, "weights_sha256": _sha256(weights)}, indent=1))
    return write_folder(folder, {WEIGHTS_FILE: write_weights, SPEC_FILE: write_spec})


def write_folder(folder: str | os.PathLike, files: dict[str, Callable[[str], None]]) -> Path:
    """Write a folder of files atomically: each ``write(path)`` fills its file in a temp folder
    beside ``folder``, in order, which is then renamed to ``folder`` (an existing one is replaced).
    A kill leaves either the old folder or the new one (and maybe a hidden temp folder), never a mix."""
    from darom.utils import _UMASK

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    try:
        for name, write in files.items():
            write(str(tmp / name))
            os.chmod(tmp / name, 0o666 & ~_UMASK)
        os.chmod(tmp, 0o777 & ~_UMASK)
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
            os.replace(folder, old / folder.name)
            os.replace(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def _sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def find_policy(path: str | os.PathLike) -> Path | None:
    """The policy folder of ``path``: ``path`` itself when it holds ``policy.json``, the folder of a
    ``policy.json`` or ``actor.safetensors`` file, a run folder's (or archived run record's) ``policy/``;
    else ``None``."""
    path = Path(path)
    if path.is_file() and path.name in (SPEC_FILE, WEIGHTS_FILE):
        path = path.parent
    if (path / SPEC_FILE).is_file():
        return path
    if (path / "policy" / SPEC_FILE).is_file():
        return path / "policy"
    return None


def read_spec(path: str | os.PathLike) -> dict[str, Any]:
    """The ``policy.json`` of a policy folder (:func:`find_policy`), checked.

    :raises FileNotFoundError: no policy folder at ``path``
    :raises DamagedArtifact: a ``policy.json`` that is not a policy spec of :data:`POLICY_FORMAT`
    """
    from darom.artifacts import DamagedArtifact, has_keys, read_json

    folder = find_policy(path)
    if folder is None:
        raise FileNotFoundError(f"no policy at {path}: expected a folder with {SPEC_FILE} and {WEIGHTS_FILE} "
                                f"(a run's policy/, python -m darom export-policy --run RUN_DIR writes it)")
    fix = f"write it again: python -m darom export-policy --run {folder.parent}"
    spec = read_json(folder / SPEC_FILE, fix=fix, check=has_keys("format", "method", "encoder", "net_arch",
                                                                 "observation_space", "action_space",
                                                                 "weights_sha256"))
    if spec is None:
        raise DamagedArtifact(folder / SPEC_FILE, "missing", fix)
    if spec["format"] != POLICY_FORMAT:
        raise DamagedArtifact(folder / SPEC_FILE, f"is of policy format {spec['format']!r}, this darom reads "
                              f"format {POLICY_FORMAT}", fix)
    return spec


def load_policy(path: str | os.PathLike) -> ShippedPolicy:
    """The deterministic actor of a policy folder, with SB3's ``predict`` (``darom.load_policy``).

    Its actions equal those of the SB3 model it was exported from, bit for bit.

    :param path: a policy folder, its ``policy.json``, or a run folder / archived run record with ``policy/``
    :raises FileNotFoundError: no policy at ``path``
    :raises DamagedArtifact: weights that are not the ones ``policy.json`` names (sha256), or do not fit it
    """
    from safetensors.torch import load_file
    from stable_baselines3.sac.policies import Actor
    from torch import nn

    from darom.agents.encoders import ENCODERS, check_encoder
    from darom.artifacts import DamagedArtifact

    spec = read_spec(path)
    folder = find_policy(path)
    assert folder is not None
    weights = folder / WEIGHTS_FILE
    fix = f"write it again: python -m darom export-policy --run {folder.parent}"
    if not weights.is_file() or _sha256(weights) != spec["weights_sha256"]:
        raise DamagedArtifact(weights, "missing" if not weights.is_file() else
                              "is not the file policy.json names (its sha256 differs)", fix)
    obs_space, act_space = _box(spec["observation_space"]), _box(spec["action_space"])
    extractor = ENCODERS[check_encoder(spec["encoder"])](obs_space, **spec["features_extractor"]["kwargs"])
    activation = getattr(nn, spec["activation_fn"], None)
    if not (isinstance(activation, type) and issubclass(activation, nn.Module)):
        raise DamagedArtifact(folder / SPEC_FILE, f"names activation_fn {spec['activation_fn']!r}, not a torch.nn "
                              "module", fix)
    actor = Actor(obs_space, act_space, net_arch=list(spec["net_arch"]), features_extractor=extractor,
                  features_dim=int(spec["features_dim"]), activation_fn=activation, use_sde=spec["use_sde"],
                  log_std_init=spec["log_std_init"], full_std=spec["full_std"], use_expln=spec["use_expln"],
                  clip_mean=spec["clip_mean"], normalize_images=spec["normalize_images"])
    try:
        actor.load_state_dict(load_file(str(weights)), strict=True)
    except RuntimeError as exc:
        raise DamagedArtifact(weights, f"does not fit the actor policy.json describes ({' '.join(str(exc).split())[:200]})",
                              fix) from exc
    return ShippedPolicy(actor, obs_space, act_space, spec, folder)
