"""A trained actor network run from its exported weights: the same action on every machine.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/exported_actor.py``.
"""

from __future__ import annotations

import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

__all__ = ["ACTIVATIONS", "ACTOR_FORMAT", "ACTOR_MEMBER", "OUTPUTS", "ExportedActor", "mlp_forward"]

#: The zip member holding a model's exported actor.
ACTOR_MEMBER = "vibrobot_actor.npz"
ACTOR_FORMAT = "vibrobot-actor-1"
#: Hidden-layer activations, by name (their code in :func:`mlp_forward`).
ACTIVATIONS = {"tanh": 0, "relu": 1}
#: Output maps, by name: clip the last layer to [-1, 1], or squash it with tanh.
OUTPUTS = {"clip": 0, "tanh": 1}


@numba.njit(cache=True)
def mlp_forward(
    x: np.ndarray, flat: np.ndarray, shapes: np.ndarray, activation: int, output: int
) -> np.ndarray:
    """The actor on a batch ``x`` (N, d), float64, with a fixed order of operations.

    ``flat`` holds the layers one after another, each as its weight (out, in) row-major and
    then its bias (out); ``shapes[k] = (out, in)``.  Hidden layers take ``activation`` (0:
    tanh, 1: ReLU); the last layer's output is clipped to [-1, 1] (``output`` 0) or squashed
    with tanh (``output`` 1).  A documented numerical kernel: sequential sums, no fast-math.
    """
    n = x.shape[0]
    n_layers = shapes.shape[0]
    width = x.shape[1]
    for k in range(n_layers):
        width = max(width, shapes[k, 0])
    out = np.empty((n, shapes[n_layers - 1, 0]))
    h = np.empty(width)
    z = np.empty(width)
    for r in range(n):
        size = x.shape[1]
        for j in range(size):
            h[j] = x[r, j]
        offset = 0
        for k in range(n_layers):
            rows, cols = shapes[k, 0], shapes[k, 1]
            bias = offset + rows * cols
            for i in range(rows):
                acc = 0.0
                base = offset + i * cols
                for j in range(cols):
                    acc += flat[base + j] * h[j]
                z[i] = acc + flat[bias + i]
            offset = bias + rows
            last = k == n_layers - 1
            for i in range(rows):
                v = z[i]
                if not last:
                    if activation == 0:
                        v = math.tanh(v)
                    elif v < 0.0:
                        v = 0.0
                elif output == 1:
                    v = math.tanh(v)
                elif v > 1.0:
                    v = 1.0
                elif v < -1.0:
                    v = -1.0
                h[i] = v
            size = rows
        for i in range(size):
            out[r, i] = h[i]
    return out


@dataclass(frozen=True)
class ExportedActor:
    """The deterministic actor of a trained policy (docs/agents_design.md).

    ``weights[k]`` (out, in) and ``biases[k]`` (out,) are float64; ``activation`` is a key of
    :data:`ACTIVATIONS`, ``output`` of :data:`OUTPUTS`.  ``act(obs)`` takes the observation as
    the network sees it (already normalised) and returns the actions, float64 (N, out).

    ``input_keys``: for a model on a Dict observation (the env's privileged option), the keys
    the actor reads, its input being their parts concatenated in this order
    (:meth:`actor_input`): ``("observation",)`` for the asymmetric actor
    (:mod:`agents.rl.asymmetric`, deployable), ``("observation", "privileged")`` for a
    privileged teacher (``MultiInputPolicy``, not deployable); empty for a Box observation.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str
    output: str
    input_keys: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_keys", tuple(str(k) for k in self.input_keys))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"actor activation {self.activation!r} is not one of {sorted(ACTIVATIONS)}")
        if self.output not in OUTPUTS:
            raise ValueError(f"actor output {self.output!r} is not one of {sorted(OUTPUTS)}")
        if not self.weights or len(self.weights) != len(self.biases):
            raise ValueError(
                f"actor needs one bias per weight, got {len(self.weights)} and {len(self.biases)}"
            )
        width = self.weights[0].shape[1] if self.weights[0].ndim == 2 else -1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or b.shape != (w.shape[0],) or w.shape[1] != width:
                raise ValueError(
                    f"actor layer {k}: weight {w.shape} and bias {b.shape} do not chain (input width {width})"
                )
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"actor layer {k} has non-finite weights")
            width = w.shape[0]
        flat = np.concatenate(
            [np.concatenate([w.ravel(), b]) for w, b in zip(self.weights, self.biases, strict=True)]
        )
        object.__setattr__(self, "_flat", np.ascontiguousarray(flat, dtype=np.float64))
        shapes = np.array([w.shape for w in self.weights], dtype=np.int64)
        object.__setattr__(self, "_shapes", shapes)

    @property
    def input_size(self) -> int:
        return int(self.weights[0].shape[1])

    @property
    def output_size(self) -> int:
        return int(self.weights[-1].shape[0])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, out), float64, for the normalised observations ``obs`` (N, in)."""
        x = np.ascontiguousarray(obs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.input_size:
            raise ValueError(f"actor takes observations of shape (N, {self.input_size}), got {x.shape}")
        return mlp_forward(x, self._flat, self._shapes, ACTIVATIONS[self.activation], OUTPUTS[self.output])

    def actor_input(self, observation: Any) -> np.ndarray:
        """The actor's input from an observation as the model's env gives it: the array itself
        (no :attr:`input_keys`), or the parts of a Dict observation under :attr:`input_keys`,
        concatenated along the last axis (``ValueError`` naming a missing key)."""
        if not self.input_keys:
            if isinstance(observation, dict):
                raise ValueError(
                    f"this actor takes an array observation, got a dict with keys {sorted(observation)}"
                )
            return np.asarray(observation)
        if not isinstance(observation, dict):
            raise ValueError(
                f"this actor reads the Dict observation keys {list(self.input_keys)}, got an array"
            )
        missing = [k for k in self.input_keys if k not in observation]
        if missing:
            raise ValueError(
                f"the observation has no key(s) {missing} (the actor reads {list(self.input_keys)})"
            )
        return np.concatenate([np.asarray(observation[k]) for k in self.input_keys], axis=-1)

    # ------------------------------------------------------------------ from SB3
    @classmethod
    def from_sb3(cls, model: Any) -> ExportedActor:
        """The deterministic actor of an SB3 model (PPO's ``ActorCriticPolicy``; the actor of
        SAC, TQC or TD3), its layers copied to float64.  ``ValueError`` for an architecture
        this format cannot express (another features extractor, a layer other than Linear
        and one activation, state-dependent exploration)."""
        # deferred: torch (train extra) is optional
        import torch.nn as nn

        policy = model.policy
        if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO, A2C
            if getattr(policy, "use_sde", False) or getattr(policy, "squash_output", False):
                raise ValueError("the exported actor does not support gSDE or squashed PPO outputs")
            extractor = policy.pi_features_extractor if hasattr(policy, "pi_features_extractor") else None
            input_keys = _input_keys(extractor)
            modules, output = [*policy.mlp_extractor.policy_net, policy.action_net], "clip"
        elif hasattr(policy, "actor") and hasattr(policy.actor, "latent_pi"):  # SAC, TQC
            actor = policy.actor
            if getattr(actor, "use_sde", False):
                raise ValueError("the exported actor does not support gSDE")
            _check_flatten(actor.features_extractor)
            modules, output, input_keys = [*actor.latent_pi, actor.mu], "tanh", ()
        elif hasattr(policy, "actor") and isinstance(getattr(policy.actor, "mu", None), nn.Sequential):  # TD3
            _check_flatten(policy.actor.features_extractor)
            modules = list(policy.actor.mu)
            if not modules or not isinstance(modules[-1], nn.Tanh):
                raise ValueError("a TD3 actor must end in Tanh")
            modules, output, input_keys = modules[:-1], "tanh", ()
        else:
            raise ValueError(f"cannot export the actor of {type(policy).__name__}")
        weights, biases, kinds = [], [], set()
        for m in modules:
            if isinstance(m, nn.Linear):
                weights.append(m.weight.detach().cpu().double().numpy().copy())
                bias = m.bias.detach().cpu().double().numpy().copy() if m.bias is not None else None
                biases.append(np.zeros(m.out_features) if bias is None else bias)
            elif isinstance(m, nn.Tanh):
                kinds.add("tanh")
            elif isinstance(m, nn.ReLU):
                kinds.add("relu")
            else:
                raise ValueError(f"the exported actor does not support the layer {m!r}")
        if len(kinds) > 1:
            raise ValueError(f"the exported actor supports one activation, got {sorted(kinds)}")
        return cls(tuple(weights), tuple(biases), kinds.pop() if kinds else "tanh", output, input_keys)

    # ------------------------------------------------------------------ the file format
    def to_bytes(self) -> bytes:
        """The ``.npz`` of docs/agents_design.md, section ``agents/rl/exported_actor.py``."""
        arrays: dict[str, np.ndarray] = {
            "format": np.array(ACTOR_FORMAT),
            "activation": np.array(self.activation),
            "output": np.array(self.output),
        }
        if self.input_keys:  # absent for a Box observation (the format of earlier zips)
            arrays["input_keys"] = np.array(list(self.input_keys))
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"weight_{k}"] = np.asarray(w, dtype=np.float64)
            arrays[f"bias_{k}"] = np.asarray(b, dtype=np.float64)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "actor") -> ExportedActor:
        """Read :meth:`to_bytes`' format (``allow_pickle=False``); ``ValueError`` naming
        ``source`` if it is damaged or not this format."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{source}: the exported actor is damaged: {err}") from None
        if str(arrays.get("format", "")) != ACTOR_FORMAT:
            raise ValueError(f"{source}: not a {ACTOR_FORMAT} exported actor")
        n = sum(1 for k in arrays if k.startswith("weight_"))
        try:
            weights = tuple(np.asarray(arrays[f"weight_{k}"], dtype=np.float64) for k in range(n))
            biases = tuple(np.asarray(arrays[f"bias_{k}"], dtype=np.float64) for k in range(n))
            keys = tuple(str(k) for k in arrays["input_keys"]) if "input_keys" in arrays else ()
            return cls(weights, biases, str(arrays["activation"]), str(arrays["output"]), keys)
        except (KeyError, ValueError) as err:
            raise ValueError(f"{source}: the exported actor is malformed: {err}") from None

    @classmethod
    def from_model_zip(cls, path: str | Path) -> ExportedActor | None:
        """The actor stored in a model zip (member :data:`ACTOR_MEMBER`), None if it has none."""
        with zipfile.ZipFile(path) as zf:
            if ACTOR_MEMBER not in zf.namelist():
                return None
            data = zf.read(ACTOR_MEMBER)
        return cls.from_bytes(data, source=f"model file {str(path)!r}")

    def add_to_zip(self, path: str | Path) -> None:
        """Append this actor to the model zip ``path`` as :data:`ACTOR_MEMBER` (the zip must
        not have one yet)."""
        with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
            if ACTOR_MEMBER in zf.namelist():
                raise ValueError(f"model file {str(path)!r} already has an exported actor")
            zf.writestr(ACTOR_MEMBER, self.to_bytes())


def _input_keys(extractor: Any) -> tuple[str, ...]:
    """The Dict keys a PPO actor's features extractor reads, in its order: () for SB3's
    ``FlattenExtractor`` (a Box), ``(key,)`` for :class:`agents.rl.asymmetric.ObservationKeyExtractor`,
    the keys of a ``CombinedExtractor`` whose parts are all ``nn.Flatten`` (on Box keys);
    ``ValueError`` for any other."""
    # deferred: stable-baselines3 and torch (train extra) are optional
    import torch.nn as nn
    from stable_baselines3.common.torch_layers import CombinedExtractor

    # deferred: imports stable-baselines3 (train extra), which is optional
    from agents.rl.asymmetric import ObservationKeyExtractor

    if extractor is None:
        return ()
    if isinstance(extractor, ObservationKeyExtractor):
        return (extractor.key,)
    if isinstance(extractor, CombinedExtractor):
        parts = dict(extractor.extractors.items())
        if not all(isinstance(m, nn.Flatten) for m in parts.values()):
            raise ValueError("the exported actor needs a CombinedExtractor of nn.Flatten parts")
        return tuple(parts)
    _check_flatten(extractor)
    return ()


def _check_flatten(extractor: Any) -> None:
    if extractor is None:
        return
    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(extractor, FlattenExtractor):
        raise ValueError(f"the exported actor needs a FlattenExtractor, got {type(extractor).__name__}")
