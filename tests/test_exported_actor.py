"""The exported actor (issue 19): the committed models' deterministic actions, in float64 with a
fixed order of operations, the same on any machine.

References: SB3's own ``predict`` (torch, float32) for what the network computes; a plain
Python evaluation in the same order for the bits; subprocesses with other numba / numpy
instruction sets and thread counts for the reproducibility.
"""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from agents.rl.exported_actor import ACTOR_MEMBER, ExportedActor, mlp_forward

PRETRAINED = ROOT / "agents" / "pretrained"
NAMES = ["ppo", "ppo_memory", "sac", "ppo_residual", "ppo_large", "ppo_memory_large"]


def _python_forward(actor: ExportedActor, x: list[float]) -> list[float]:
    """The actor in plain Python floats (IEEE doubles, no fused multiply-add), summing in the
    documented order: the reference for the compiled kernel's bits."""
    h = [float(v) for v in x]
    for k, (w, b) in enumerate(zip(actor.weights, actor.biases, strict=True)):
        z = []
        for i in range(w.shape[0]):
            acc = 0.0
            for j in range(w.shape[1]):
                acc += float(w[i, j]) * h[j]
            z.append(acc + float(b[i]))
        if k < len(actor.weights) - 1:
            h = [math.tanh(v) for v in z] if actor.activation == "tanh" else [max(v, 0.0) for v in z]
        elif actor.output == "tanh":
            h = [math.tanh(v) for v in z]
        else:
            h = [min(max(v, -1.0), 1.0) for v in z]
    return h


def _small_actor(activation: str, output: str) -> ExportedActor:
    rng = np.random.default_rng(4)
    shapes = [(5, 3), (4, 5), (2, 4)]
    return ExportedActor(
        tuple(rng.normal(size=s) for s in shapes),
        tuple(rng.normal(size=s[0]) for s in shapes),
        activation,
        output,
    )


@pytest.mark.parametrize(("activation", "output"), [("tanh", "clip"), ("relu", "tanh"), ("relu", "clip")])
def test_kernel_is_the_documented_order_bit_for_bit(activation, output):
    actor = _small_actor(activation, output)
    x = np.random.default_rng(5).normal(size=(40, 3)) * 3
    got = actor.act(x)
    for r in range(x.shape[0]):
        assert got[r].tolist() == _python_forward(actor, x[r].tolist())
    # the output map is applied: clipped into [-1, 1] or squashed
    assert np.all(np.abs(got) <= 1.0)
    if output == "clip":
        assert np.any(np.abs(got) == 1.0)  # this actor saturates somewhere (the clip is exercised)


@pytest.mark.parametrize("name", NAMES)
def test_committed_models_carry_their_actor_and_it_is_the_trained_network(name):
    """The zip's actor is the SB3 model's (exported from it again, weight for weight) and acts
    as SB3's deterministic predict does, within float32 rounding."""
    pytest.importorskip("torch")
    from agents.rl.model_files import load_model
    from agents.rl.policy import SB3Policy

    path = PRETRAINED / f"{name}.zip"
    stored = ExportedActor.from_model_zip(path)
    assert stored is not None
    model, _ = load_model(path)
    fresh = ExportedActor.from_sb3(model)
    for a, b in zip(stored.weights + stored.biases, fresh.weights + fresh.biases, strict=True):
        assert np.array_equal(a, b)
    assert (stored.activation, stored.output) == (fresh.activation, fresh.output)
    x = np.random.default_rng(0).normal(size=(300, stored.input_size)).astype(np.float32)
    expected, _ = model.predict(x, deterministic=True)
    assert np.abs(stored.act(x.astype(np.float64)) - np.clip(expected, -1, 1)).max() < 5e-6
    # and SB3Policy uses it (normalisation applied in float64), close to the torch path
    policy = SB3Policy.load(path)
    learned = getattr(policy, "learned", policy)
    obs = np.random.default_rng(1).normal(size=(50, stored.input_size))
    torch_actions, _ = learned.model.predict(learned.normalize(obs).astype(np.float32), deterministic=True)
    ours, _ = learned.predict(obs)
    assert np.abs(ours - np.clip(torch_actions, -1, 1)).max() < 5e-6


def test_round_trip_and_damaged_files(tmp_path):
    actor = _small_actor("tanh", "clip")
    again = ExportedActor.from_bytes(actor.to_bytes())
    for a, b in zip(actor.weights + actor.biases, again.weights + again.biases, strict=True):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="damaged"):
        ExportedActor.from_bytes(actor.to_bytes()[:100], source="x")
    # an npz holding a pickled object is refused (allow_pickle=False), not unpickled
    buf = io.BytesIO()
    np.savez(buf, format=np.array("vibrobot-actor-1"), activation=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError):
        ExportedActor.from_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="not a vibrobot-actor"):
        buf = io.BytesIO()
        np.savez(buf, weight_0=np.zeros((2, 2)))
        ExportedActor.from_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="do not chain"):
        ExportedActor((np.zeros((3, 2)), np.zeros((2, 4))), (np.zeros(3), np.zeros(2)), "tanh", "clip")
    with pytest.raises(ValueError, match="activation"):
        ExportedActor((np.zeros((2, 2)),), (np.zeros(2),), "gelu", "clip")
    z = tmp_path / "m.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("data", "{}")
    assert ExportedActor.from_model_zip(z) is None
    actor.add_to_zip(z)
    assert ExportedActor.from_model_zip(z).activation == "tanh"
    with pytest.raises(ValueError, match="already"):
        actor.add_to_zip(z)


def test_policy_loads_without_torch_and_a_zip_without_actor_still_loads(tmp_path):
    """A committed model acts without importing torch; an older zip with no exported actor
    loads through torch and acts the same, bit for bit."""
    code = (
        "import sys, json, numpy as np\n"
        "from agents.rl.policy import SB3Policy\n"
        f"p = SB3Policy.load({str(PRETRAINED / 'ppo.zip')!r})\n"
        "a, _ = p.predict(np.linspace(-1, 1, 16).reshape(2, 8))\n"
        "print(json.dumps({'torch': 'torch' in sys.modules, 'a': a.tolist()}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["torch"] is False
    pytest.importorskip("torch")
    from agents.rl.policy import SB3Policy

    old = tmp_path / "old.zip"
    with zipfile.ZipFile(PRETRAINED / "ppo.zip") as src, zipfile.ZipFile(old, "w") as dst:
        for item in src.infolist():
            if item.filename != ACTOR_MEMBER:
                dst.writestr(item, src.read(item.filename))
    assert ExportedActor.from_model_zip(old) is None
    a, _ = SB3Policy.load(old).predict(np.linspace(-1, 1, 16).reshape(2, 8))
    assert a.tolist() == result["a"]


_CHILD = """
import json, sys, numpy as np
from agents.rl.policy import SB3Policy
obs = np.load(sys.argv[1])
out = {}
for name in %r:
    p = SB3Policy.load("%s/" + name + ".zip")
    learned = getattr(p, "learned", p)
    x = obs[:, : learned.obs_sizes[0]]
    out[name] = learned.actor.act(learned.normalize(x)).tolist()
print(json.dumps(out))
"""


def test_actions_are_the_same_with_other_instruction_sets_and_threads(tmp_path):
    """The committed models' actions, bit for bit, in a process whose numba compiles for a
    generic x86-64 / aarch64 CPU (no AVX, no FMA) with one thread and whose numpy may not use
    its AVX / AVX-512 kernels, and in one that uses everything the host has."""
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(200, 9)) * 2
    np.save(tmp_path / "obs.npy", obs)
    code = _CHILD % (NAMES, PRETRAINED)
    runs = []
    for env in (
        {},
        {
            "NUMBA_CPU_NAME": "generic",
            "NUMBA_CPU_FEATURES": "",
            "NUMBA_NUM_THREADS": "1",
            "NUMBA_CACHE_DIR": str(tmp_path / "numba_generic"),
            "NPY_DISABLE_CPU_FEATURES": _numpy_dispatch_features(),
            "OMP_NUM_THREADS": "1",
        },
    ):
        full = {**os.environ, **env}
        out = subprocess.run(
            [sys.executable, "-c", code, str(tmp_path / "obs.npy")],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=full,
        )
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert runs[0] == runs[1]
    # and the parent process (host CPU, default threads) agrees
    from agents.rl.policy import SB3Policy

    for name in NAMES:
        p = SB3Policy.load(PRETRAINED / f"{name}.zip")
        learned = getattr(p, "learned", p)
        x = obs[:, : learned.obs_sizes[0]]
        assert learned.actor.act(learned.normalize(x)).tolist() == runs[0][name], name


def _numpy_dispatch_features() -> str:
    """numpy's dispatched (not baseline) CPU features on this machine, to switch off."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return " ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f))


def test_mlp_forward_needs_no_particular_layout():
    """Strided input is copied to the kernel's layout (the result is the contiguous one's)."""
    actor = _small_actor("relu", "tanh")
    x = np.random.default_rng(3).normal(size=(10, 6))[:, ::2]
    assert actor.act(x).tolist() == actor.act(np.ascontiguousarray(x)).tolist()
    assert mlp_forward.__doc__ and "fixed order" in mlp_forward.__doc__


def test_packaged_models_load_by_name_from_any_directory(tmp_path, monkeypatch):
    """Issue 20, item 11: ``SB3Policy.load("ppo_memory")`` from any working directory; the
    path form stays for the user's own files, and a name that is neither is refused."""
    from agents.rl.policy import SB3Policy

    monkeypatch.chdir(tmp_path)
    by_name = SB3Policy.load("ppo_memory")
    assert Path(by_name.path).resolve() == (PRETRAINED / "ppo_memory.zip").resolve()
    by_path = SB3Policy.load(PRETRAINED / "ppo_memory.zip")
    obs = np.linspace(-1, 1, 18).reshape(2, 9)
    assert by_name.predict(obs)[0].tolist() == by_path.predict(obs)[0].tolist()
    (tmp_path / "ppo_memory.zip").write_bytes(b"not a zip")  # the user's own file comes first
    with pytest.raises(ValueError, match="ppo_memory.zip"):
        SB3Policy.load("ppo_memory.zip")
    with pytest.raises(ValueError, match="no_such_model"):
        SB3Policy.load("no_such_model")
