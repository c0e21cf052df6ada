"""A Stable-Baselines3 ``MlpPolicy`` (PPO, A2C) saved as ``model.zip``, as a plaid policy
(``plaid eval --sb3 model.zip``); Stable-Baselines3 itself is not needed.

What is read, and how (nothing in the zip is unpickled or run):

- ``policy.pth``: the weights, with ``torch.load(weights_only=True)`` (tensors only);
- ``data``: JSON, read with ``json.loads`` for its plain fields: ``use_sde``, and the
  readable text SB3 writes beside each pickled value (the ``:serialized:`` entries, never
  decoded): the action space's bounds, the observation space's shape, ``policy_kwargs``'
  ``activation_fn``.

The weights must have the layout of SB3's ``ActorCriticPolicy`` with its flattening
features extractor (what ``"MlpPolicy"`` builds): ``mlp_extractor.policy_net`` and
``value_net`` (Linear layers at even indices, any widths), ``action_net``, ``value_net``,
``log_std``, for plaid's observation (51 numbers blind, ``features=("character",)``; 101
sighted) and 11 actions; the saved action space says the env's action mode (plaid's
joint limits: ``absolute``, [-1, 1]: ``residual``). The residual scale is not in the file
(it is an env option): give the one the model was trained with (default 1, the env's).
Models trained on ``VecNormalize``d observations are scored wrongly: SB3 keeps those
statistics in a separate pickle, which plaid does not read.

The policy's action is SB3's deterministic one (``model.predict(obs, deterministic=True)``:
the mean, clipped to the action space), turned into PD targets as the env does.
"""

from __future__ import annotations

import io
import json
import pickle
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import ArtifactError
from ..sim import actions as sim_actions, biped, observations as obs_mod

#: the policy's weights in an SB3 zip, and a bound on their size (an MlpPolicy of
#: [512, 256] is about 1 MB)
WEIGHTS = "policy.pth"
MAX_WEIGHTS_BYTES = 256 * 2**20
#: the activations an MlpPolicy may name in policy_kwargs (torch.nn classes, no options)
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus")
FEATURES_BY_SIZE = {obs_mod.N_CHARACTER: ("character",),
                    obs_mod.OBS_DIM: ("character", "terrain")}
_LAYER = re.compile(r"mlp_extractor\.(policy_net|value_net)\.(\d+)\.(weight|bias)")


class SB3Policy:
    """``act(full observations (N, OBS_DIM)) -> PD targets (N, 11)``, as plaid's evaluation
    calls a policy. ``features``, ``action_mode``, ``residual_scale``, ``net_arch`` and
    ``activation`` describe it."""

    def __init__(self, pi: nn.Module, features: tuple[str, ...], action_mode: str,
                 residual_scale: float, net_arch: list[int], activation: str):
        self.pi, self.features, self.action_mode = pi, features, action_mode
        self.residual_scale, self.net_arch, self.activation = residual_scale, net_arch, activation
        self.index = obs_mod.select_index(features)
        if action_mode == "residual":
            self.low, self.high = np.float32(-1.0), np.float32(1.0)
        else:
            self.low = biped.JOINT_LOW.astype(np.float32)
            self.high = biped.JOINT_HIGH.astype(np.float32)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        # C order, as SB3's envs give it (torch's products round by memory layout)
        x = torch.as_tensor(np.ascontiguousarray(np.asarray(obs, np.float32)[:, self.index]))
        a = np.clip(self.pi(x).numpy(), self.low, self.high)
        if self.action_mode == "residual":
            return sim_actions.residual_targets(obs, a, self.residual_scale)
        return a.astype(np.float64)

    def describe(self) -> dict:
        return {"format": "sb3", "features": list(self.features),
                "action_mode": self.action_mode, "residual_scale": self.residual_scale,
                "net_arch": self.net_arch, "activation": self.activation}


def _refuse(path: Path, why: str) -> ArtifactError:
    return ArtifactError(
        f"{path}: not a Stable-Baselines3 MlpPolicy for plaid's env: {why}. plaid eval --sb3 "
        "reads the model.zip that SB3's model.save() writes for PPO or A2C with "
        '"MlpPolicy" trained on a plaid/Biped2D-* env (51 observations blind, 101 sighted; '
        "11 actions); nothing in the file was run.")


def _read_zip(path: Path) -> tuple[dict, dict]:
    """The zip's ``data`` JSON and its ``policy.pth`` weights (tensors only)."""
    if not path.is_file():
        raise ArtifactError(f"{path}: no such file; give the model.zip that SB3's "
                            "model.save() wrote")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if WEIGHTS not in names or "data" not in names:
                torch_file = any(n.endswith("/data.pkl") for n in names)
                raise _refuse(path, f"the zip has no {WEIGHTS} or no data entry" + (
                    " (it is a torch file: a plaid policy .pt is given without --sb3)"
                    if torch_file else
                    f" (it holds {', '.join(sorted(names)[:6]) or 'nothing'})"))
            if z.getinfo(WEIGHTS).file_size > MAX_WEIGHTS_BYTES:
                raise _refuse(path, f"its {WEIGHTS} is over {MAX_WEIGHTS_BYTES >> 20} MiB")
            data_text, weights = z.read("data"), z.read(WEIGHTS)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as e:
        raise _refuse(path, f"it is not a readable zip file ({e})") from e
    except OSError as e:
        raise ArtifactError(f"could not read {path}: {e.strerror or e}") from e
    try:
        data = json.loads(data_text)
    except (ValueError, UnicodeDecodeError) as e:
        raise _refuse(path, "its data entry is not JSON") from e
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise _refuse(path, f"its {WEIGHTS} holds Python objects other than tensors, which "
                      "plaid refuses to load (it may be malicious)") from e
    except Exception as e:  # noqa: BLE001 - torch raises many types for damaged files
        raise _refuse(path, f"its {WEIGHTS} is not a readable torch file "
                      f"({type(e).__name__})") from e
    if not isinstance(data, dict) or not isinstance(state, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise _refuse(path, f"its {WEIGHTS} is not a dict of named tensors")
    return data, state


def _chain(path: Path, state: dict, net: str, width: int) -> tuple[list[nn.Linear], int]:
    """The Linear layers of ``mlp_extractor.<net>`` (indices 0, 2, 4...), checked to chain
    from ``width`` inputs; the layers and the last width."""
    idx = sorted({int(m.group(2)) for k in state if (m := _LAYER.fullmatch(k))
                  and m.group(1) == net})
    if idx != list(range(0, 2 * len(idx), 2)):
        raise _refuse(path, f"the layers of mlp_extractor.{net} are {idx}, not 0, 2, 4...")
    layers = []
    for i in idx:
        w, b = state.get(f"mlp_extractor.{net}.{i}.weight"), state.get(
            f"mlp_extractor.{net}.{i}.bias")
        if w is None or b is None or w.ndim != 2 or w.shape[1] != width or b.shape != w.shape[:1]:
            got = "missing" if w is None or b is None else f"{tuple(w.shape)}"
            raise _refuse(path, f"mlp_extractor.{net}.{i} has weights {got}, expected "
                          f"(width, {width}) after {width} numbers")
        layers.append(_linear(w, b))
        width = w.shape[0]
    return layers, width


def _linear(w: torch.Tensor, b: torch.Tensor) -> nn.Linear:
    layer = nn.Linear(w.shape[1], w.shape[0])
    layer.load_state_dict({"weight": w.float(), "bias": b.float()})
    return layer


def _check_layout(path: Path, state: dict) -> tuple[tuple[str, ...], list[nn.Linear], nn.Linear]:
    """The observation groups, the actor's hidden layers and its last layer, from weights
    checked against SB3's MlpPolicy layout for plaid's env."""
    heads = {"action_net.weight", "action_net.bias", "value_net.weight", "value_net.bias",
             "log_std"}
    other = sorted(k for k in state if k not in heads and not _LAYER.fullmatch(k))
    if other or not heads <= set(state):
        what = (f"unexpected weights {', '.join(other[:4])}" if other
                else f"no {', '.join(sorted(heads - set(state)))}")
        raise _refuse(path, f"{what} (a CNN, a custom extractor, SAC/TD3's networks?)")
    first = state.get("mlp_extractor.policy_net.0.weight", state["action_net.weight"])
    n_obs = first.shape[1] if first.ndim == 2 else -1
    if n_obs not in FEATURES_BY_SIZE:
        raise _refuse(path, f"it reads {n_obs} observations")
    hidden, width = _chain(path, state, "policy_net", n_obs)
    _, vf_width = _chain(path, state, "value_net", n_obs)
    n_act = len(biped.JOINTS)
    expect = {"action_net.weight": (n_act, width), "action_net.bias": (n_act,),
              "value_net.weight": (1, vf_width), "value_net.bias": (1,), "log_std": (n_act,)}
    for k, shape in expect.items():
        if tuple(state[k].shape) != shape:
            raise _refuse(path, f"{k} has shape {tuple(state[k].shape)}, expected {shape} "
                          f"({n_act} actions; gSDE policies are not read)")
    bad = [k for k, t in state.items() if not (t.is_floating_point() and torch.isfinite(t).all())]
    if bad:
        raise _refuse(path, f"its weights {', '.join(sorted(bad)[:3])} are not finite numbers")
    return FEATURES_BY_SIZE[n_obs], hidden, _linear(state["action_net.weight"],
                                                     state["action_net.bias"])


def _numbers(text) -> np.ndarray | None:
    """A numpy array's printed text (``'[-1. -1. ...]'``) as numbers, or None."""
    try:
        return np.array(str(text).replace("[", " ").replace("]", " ").split(), dtype=float)
    except ValueError:
        return None


def _action_mode(path: Path, data: dict) -> str:
    space = data.get("action_space")
    low, high = (_numbers(space.get(k)) if isinstance(space, dict) else None
                 for k in ("low", "high"))
    n = len(biped.JOINTS)
    if low is None or high is None or low.shape != (n,) or high.shape != (n,):
        raise _refuse(path, "its data holds no action space of 11 bounded numbers")
    for mode, (lo, hi) in {"residual": (-1.0, 1.0),
                           "absolute": (biped.JOINT_LOW, biped.JOINT_HIGH)}.items():
        if np.allclose(low, lo, atol=1e-6) and np.allclose(high, hi, atol=1e-6):
            return mode
    raise _refuse(path, f"its action space [{low.min():g}, {high.max():g}] is neither plaid's "
                  "PD targets (action_mode='absolute') nor residuals in [-1, 1]")


def _activation(path: Path, data: dict) -> str:
    if data.get("use_sde"):
        raise _refuse(path, "it was trained with gSDE (use_sde=True)")
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise _refuse(path, "its policy_kwargs are not readable")
    for key in ("features_extractor_class", "squash_output"):
        if key in kwargs and "FlattenExtractor" not in str(kwargs[key]) \
                and str(kwargs[key]) != "False":
            raise _refuse(path, f"its policy_kwargs set {key} ({kwargs[key]})")
    given = kwargs.get("activation_fn")
    if given is None:
        return "Tanh"  # MlpPolicy's default
    m = re.fullmatch(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(given))
    if not m or m.group(1) not in ACTIVATIONS:
        raise _refuse(path, f"its activation_fn {given} is not one of {', '.join(ACTIVATIONS)}")
    return m.group(1)


def load_sb3_policy(path: str | Path, residual_scale: float = 1.0) -> SB3Policy:
    """An SB3 MlpPolicy zip as a plaid policy (module docstring); an ArtifactError naming
    the file and what is wrong with it otherwise."""
    path = Path(path)
    data, state = _read_zip(path)
    features, hidden, head = _check_layout(path, state)
    mode, activation = _action_mode(path, data), _activation(path, data)
    shape = _numbers((data.get("observation_space") or {}).get("_shape")
                     if isinstance(data.get("observation_space"), dict) else None)
    if shape is not None and shape.size and shape.tolist() != [len(obs_mod.select_index(
            features))]:
        raise _refuse(path, f"its observation space has shape {shape.astype(int).tolist()}, "
                      f"its weights read {len(obs_mod.select_index(features))} numbers")
    if mode == "absolute" and residual_scale != 1.0:
        raise ArtifactError(f"{path}: its action space is PD target angles "
                            "(action_mode='absolute'); a residual scale applies to residual "
                            "actions only")
    layers: list[nn.Module] = []
    for layer in hidden:
        layers += [layer, getattr(nn, activation)()]
    pi = nn.Sequential(*layers, head).eval()
    return SB3Policy(pi, features, mode, float(residual_scale),
                     [layer.out_features for layer in hidden], activation)
