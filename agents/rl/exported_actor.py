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

__all__ = [
    "ACTIVATIONS",
    "ACTOR_FORMAT",
    "ACTOR_MEMBER",
    "LSTM_ARRAYS",
    "OUTPUTS",
    "RECURRENT_ACTOR_FORMAT",
    "ExportedActor",
    "lstm_forward",
    "mlp_forward",
]

#: The zip member holding a model's exported actor.
ACTOR_MEMBER = "vibrobot_actor.npz"
ACTOR_FORMAT = "vibrobot-actor-1"
#: The format of an actor with an LSTM before its MLP (RecurrentPPO): the arrays of
#: :data:`ACTOR_FORMAT` plus :data:`LSTM_ARRAYS` (a reader of version 1 alone refuses it).
RECURRENT_ACTOR_FORMAT = "vibrobot-recurrent-actor-1"
#: The LSTM's arrays, torch's ``nn.LSTM`` parameters of its one layer (gate rows i, f, g, o).
LSTM_ARRAYS = ("lstm_weight_ih", "lstm_weight_hh", "lstm_bias_ih", "lstm_bias_hh")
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


@numba.njit(cache=True)
def lstm_forward(
    x: np.ndarray,
    state: np.ndarray,
    w_ih: np.ndarray,
    w_hh: np.ndarray,
    b_ih: np.ndarray,
    b_hh: np.ndarray,
) -> np.ndarray:
    """One step of a one-layer LSTM on a batch: the new state (N, 2H), ``[h', c']``, from the
    inputs ``x`` (N, d) and the state ``state`` (N, 2H), ``[h, c]``, float64.

    torch's ``nn.LSTM`` cell, its gate rows in torch's order i, f, g, o (rows ``0:H``,
    ``H:2H``, ``2H:3H``, ``3H:4H`` of ``w_ih`` (4H, d), ``w_hh`` (4H, H), ``b_ih``, ``b_hh``):
    ``z = (W_ih x + b_ih) + (W_hh h + b_hh)``, ``i = s(z_i)``, ``f = s(z_f)``, ``g = tanh(z_g)``,
    ``o = s(z_o)`` with ``s(v) = 1 / (1 + exp(-v))``, ``c' = f c + i g``, ``h' = o tanh(c')``.
    Sequential sums, no fast-math, like :func:`mlp_forward`.
    """
    n = x.shape[0]
    d = x.shape[1]
    hidden = w_hh.shape[1]
    out = np.empty((n, 2 * hidden))
    z = np.empty(4 * hidden)
    for r in range(n):
        for q in range(4 * hidden):
            acc = 0.0
            for j in range(d):
                acc += w_ih[q, j] * x[r, j]
            acc_h = 0.0
            for j in range(hidden):
                acc_h += w_hh[q, j] * state[r, j]
            z[q] = (acc + b_ih[q]) + (acc_h + b_hh[q])
        for q in range(hidden):
            gate_i = 1.0 / (1.0 + math.exp(-z[q]))
            gate_f = 1.0 / (1.0 + math.exp(-z[hidden + q]))
            gate_g = math.tanh(z[2 * hidden + q])
            gate_o = 1.0 / (1.0 + math.exp(-z[3 * hidden + q]))
            c_new = gate_f * state[r, hidden + q] + gate_i * gate_g
            out[r, hidden + q] = c_new
            out[r, q] = gate_o * math.tanh(c_new)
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

    ``lstm``: for a recurrent actor (sb3-contrib's RecurrentPPO), the four arrays of
    :data:`LSTM_ARRAYS` of its one LSTM layer (:func:`lstm_forward`), whose output ``h``
    feeds the MLP; None for a feed-forward actor.  A recurrent actor runs with
    :meth:`step` on a state (N, :attr:`state_size`) that is ``[h, c]``, zero at an
    episode's start; :meth:`act` refuses it.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str
    output: str
    input_keys: tuple[str, ...] = ()
    lstm: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_keys", tuple(str(k) for k in self.input_keys))
        if self.lstm is not None:
            self._check_lstm()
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

    def _check_lstm(self) -> None:
        if len(self.lstm) != len(LSTM_ARRAYS):
            raise ValueError(f"actor LSTM needs the {len(LSTM_ARRAYS)} arrays {list(LSTM_ARRAYS)}")
        w_ih, w_hh, b_ih, b_hh = (np.ascontiguousarray(a, dtype=np.float64) for a in self.lstm)
        hidden = w_hh.shape[1] if w_hh.ndim == 2 else -1
        if (
            w_ih.ndim != 2
            or w_hh.shape != (4 * hidden, hidden)
            or w_ih.shape[0] != 4 * hidden
            or b_ih.shape != (4 * hidden,)
            or b_hh.shape != (4 * hidden,)
        ):
            shapes = [a.shape for a in (w_ih, w_hh, b_ih, b_hh)]
            raise ValueError(f"actor LSTM arrays {list(LSTM_ARRAYS)} have inconsistent shapes {shapes}")
        if not all(np.isfinite(a).all() for a in (w_ih, w_hh, b_ih, b_hh)):
            raise ValueError("actor LSTM has non-finite weights")
        if self.weights and self.weights[0].ndim == 2 and self.weights[0].shape[1] != hidden:
            raise ValueError(
                f"actor LSTM of {hidden} units does not feed the first layer {self.weights[0].shape}"
            )
        object.__setattr__(self, "lstm", (w_ih, w_hh, b_ih, b_hh))

    @property
    def recurrent(self) -> bool:
        """Whether the actor has an LSTM (runs with :meth:`step`)."""
        return self.lstm is not None

    @property
    def state_size(self) -> int:
        """The width of the recurrent state ``[h, c]`` (0 for a feed-forward actor)."""
        return 0 if self.lstm is None else 2 * int(self.lstm[1].shape[1])

    @property
    def input_size(self) -> int:
        if self.lstm is not None:
            return int(self.lstm[0].shape[1])
        return int(self.weights[0].shape[1])

    @property
    def output_size(self) -> int:
        return int(self.weights[-1].shape[0])

    def _input(self, obs: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(obs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.input_size:
            raise ValueError(f"actor takes observations of shape (N, {self.input_size}), got {x.shape}")
        return x

    def _mlp(self, x: np.ndarray) -> np.ndarray:
        return mlp_forward(x, self._flat, self._shapes, ACTIVATIONS[self.activation], OUTPUTS[self.output])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, out), float64, for the normalised observations ``obs`` (N, in) of a
        feed-forward actor (``ValueError`` for a recurrent one: :meth:`step`)."""
        if self.lstm is not None:
            raise ValueError("a recurrent actor needs its state: call step(obs, state)")
        return self._mlp(self._input(obs))

    def initial_state(self, n: int) -> np.ndarray:
        """The state (n, :attr:`state_size`) of ``n`` episodes at their start: zeros."""
        return np.zeros((int(n), self.state_size))

    def step(self, obs: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """``(actions (N, out), new state)`` for the normalised observations ``obs`` (N, in):
        a recurrent actor advances its LSTM from ``state`` (N, :attr:`state_size`; None: the
        episodes' start) and acts on the new ``h``; a feed-forward one ignores ``state`` and
        returns None for it."""
        x = self._input(obs)
        if self.lstm is None:
            return self._mlp(x), None
        n = x.shape[0]
        st = self.initial_state(n) if state is None else np.ascontiguousarray(state, dtype=np.float64)
        if st.shape != (n, self.state_size):
            raise ValueError(
                f"recurrent actor state must have shape ({n}, {self.state_size}), got {st.shape}"
            )
        new = lstm_forward(x, st, *self.lstm)
        return self._mlp(np.ascontiguousarray(new[:, : self.state_size // 2])), new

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
        lstm = None
        if isinstance(getattr(policy, "lstm_actor", None), nn.LSTM):  # RecurrentPPO
            lstm = _lstm_arrays(policy.lstm_actor)
        if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO, A2C, RecurrentPPO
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
        activation = kinds.pop() if kinds else "tanh"
        return cls(tuple(weights), tuple(biases), activation, output, input_keys, lstm)

    # ------------------------------------------------------------------ the file format
    def to_bytes(self) -> bytes:
        """The ``.npz`` of docs/agents_design.md, section ``agents/rl/exported_actor.py``."""
        arrays: dict[str, np.ndarray] = {
            "format": np.array(ACTOR_FORMAT if self.lstm is None else RECURRENT_ACTOR_FORMAT),
            "activation": np.array(self.activation),
            "output": np.array(self.output),
        }
        if self.input_keys:  # absent for a Box observation (the format of earlier zips)
            arrays["input_keys"] = np.array(list(self.input_keys))
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            arrays[f"weight_{k}"] = np.asarray(w, dtype=np.float64)
            arrays[f"bias_{k}"] = np.asarray(b, dtype=np.float64)
        if self.lstm is not None:
            arrays.update(zip(LSTM_ARRAYS, self.lstm, strict=True))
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
        fmt = str(arrays.get("format", ""))
        if fmt not in (ACTOR_FORMAT, RECURRENT_ACTOR_FORMAT):
            raise ValueError(f"{source}: not a {ACTOR_FORMAT} or {RECURRENT_ACTOR_FORMAT} exported actor")
        n = sum(1 for k in arrays if k.startswith("weight_"))
        try:
            weights = tuple(np.asarray(arrays[f"weight_{k}"], dtype=np.float64) for k in range(n))
            biases = tuple(np.asarray(arrays[f"bias_{k}"], dtype=np.float64) for k in range(n))
            keys = tuple(str(k) for k in arrays["input_keys"]) if "input_keys" in arrays else ()
            lstm = None
            if fmt == RECURRENT_ACTOR_FORMAT:
                lstm = tuple(np.asarray(arrays[k], dtype=np.float64) for k in LSTM_ARRAYS)
            return cls(weights, biases, str(arrays["activation"]), str(arrays["output"]), keys, lstm)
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


def _lstm_arrays(lstm: Any) -> tuple[np.ndarray, ...]:
    """The float64 copies of the parameters of ``lstm`` (torch's ``nn.LSTM``) in the order of
    :data:`LSTM_ARRAYS`; ``ValueError`` for an LSTM :func:`lstm_forward` does not compute
    (several layers, bidirectional, projected, without biases)."""
    if lstm.num_layers != 1 or lstm.bidirectional or getattr(lstm, "proj_size", 0) or not lstm.bias:
        raise ValueError(
            "the exported actor supports one unidirectional LSTM layer with biases, got "
            f"num_layers={lstm.num_layers}, bidirectional={lstm.bidirectional}, bias={lstm.bias}"
        )
    names = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")
    return tuple(getattr(lstm, k).detach().cpu().double().numpy().copy() for k in names)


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
