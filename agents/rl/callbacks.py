"""Stable-Baselines3 callbacks of :func:`agents.rl.training.train` (importing this module
imports SB3)."""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.exported_actor import ExportedActor
from agents.rl.model_files import checkpoint_files

#: The columns of ``eval_log.csv``.
EVAL_LOG_COLUMNS = ("timesteps", "wall_time_s", "mean_reward", "std_reward", "mean_abs_error", "terminated")

__all__ = [
    "EVAL_LOG_COLUMNS",
    "CheckpointReportCallback",
    "ExportedPredictor",
    "MetaCheckpointCallback",
    "PlainProgressCallback",
    "SaveBestCallback",
    "SeededEvalCallback",
]


class ExportedPredictor:
    """A model as :class:`agents.rl.policy.SB3Policy` will run it once saved: deterministic
    actions from its exported actor (:mod:`agents.rl.exported_actor`) on the (normalised,
    float32) observations, a recurrent actor's state carried per env copy and reset at an
    episode's start; stochastic ones, and every other attribute, the model's.  The
    evaluation callback evaluates through it, so a logged validation error is what the saved
    model gives when it is reloaded."""

    def __init__(self, model: Any):
        self.model = model
        self.actor = ExportedActor.from_sb3(model)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        if not deterministic:
            return self.model.predict(observation, state, episode_start, deterministic)
        # a Dict observation (the privileged option): the keys the actor reads, concatenated
        obs = np.asarray(self.actor.actor_input(observation), dtype=np.float32)
        single = obs.ndim == 1
        obs = obs[None, :] if single else obs
        if not self.actor.recurrent:
            actions = self.actor.act(obs).astype(np.float32)
            return (actions[0] if single else actions), state
        # a recurrent actor (RecurrentPPO): its state [h, c] per env copy, zero where an
        # episode starts, as SB3Policy carries it in the benchmark
        n = obs.shape[0]
        st = self.actor.initial_state(n) if state is None else np.array(state, dtype=np.float64)
        st = st.reshape(n, self.actor.state_size)
        if episode_start is not None:
            st[np.asarray(episode_start, dtype=bool).reshape(n)] = 0.0
        actions, st = self.actor.step(obs, st)
        actions = actions.astype(np.float32)
        return (actions[0] if single else actions), (st[0] if single else st)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)


class SeededEvalCallback(EvalCallback):
    """EvalCallback that reseeds the eval env before every evaluation (the same held-out
    episodes each time) and logs ``eval_log.csv``: timesteps, wall time, mean reward, the
    benchmark's metric -- the mean over episodes of each episode's mean ``|v - r| / v_top``,
    measured from the steps' ``info`` (``mean_velocity``, ``target``), so it is right whatever
    the reward (VibroBot-v1's reward is the improvement over standing still, not ``-|v - r|``)
    -- and the number of episodes that ended at the envelope (``terminated``).  A terminated
    episode's error is over the steps it ran.  ``v_top`` is the velocity scale.

    ``history`` (an :class:`agents.rl.run_folder.RunHistory`, when resuming) continues the
    evaluation history (``evaluations.npz`` keeps the earlier evaluations) and the best score
    (``callback_on_new_best`` runs only for an evaluation better than the earlier best).
    ``t_start`` is the ``time.perf_counter()`` origin of the logged wall times.
    """

    def __init__(
        self,
        *args: Any,
        eval_seed: int = EVAL_SEED,
        csv_path: str | None = None,
        t_start: float | None = None,
        history: Any = None,
        v_top: float = 1.0,
        **kwargs: Any,
    ):
        super().__init__(*args, **kwargs)
        self.v_top = float(v_top)
        self._error_sums: dict[int, float] = {}
        self._step_counts: dict[int, int] = {}
        self._episode_errors: list[float] = []
        self._terminated = 0
        self.eval_seed = eval_seed
        self.csv_path = csv_path
        self.t_start = time.perf_counter() if t_start is None else t_start
        if history is not None:
            self.evaluations_timesteps = list(history.timesteps)
            self.evaluations_results = [list(r) for r in history.results]
            self.evaluations_length = [list(n) for n in history.ep_lengths]
            self.best_mean_reward = float(history.best_mean_reward)

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        """Called by ``evaluate_policy`` for every counted step of copy ``locals_["i"]``."""
        super()._log_success_callback(locals_, globals_)
        i, info = int(locals_["i"]), locals_["info"]
        self._error_sums[i] = self._error_sums.get(i, 0.0) + abs(info["mean_velocity"] - info["target"])
        self._step_counts[i] = self._step_counts.get(i, 0) + 1
        if locals_["done"]:
            self._episode_errors.append(self._error_sums[i] / self._step_counts[i] / self.v_top)
            self._terminated += int(info.get("terminal_event", 0) != 0)
            self._error_sums[i], self._step_counts[i] = 0.0, 0

    def _on_step(self) -> bool:
        due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        model = self.model
        if due:
            self.eval_env.seed(self.eval_seed)
            self._error_sums, self._step_counts, self._episode_errors = {}, {}, []
            self._terminated = 0
            self.model = ExportedPredictor(model)  # evaluate what the saved model will do
        try:
            ok = super()._on_step()
        finally:
            self.model = model
        if due and self.csv_path and self.evaluations_results:
            rewards = np.asarray(self.evaluations_results[-1], dtype=float)
            new = not Path(self.csv_path).exists()
            with open(self.csv_path, "a", newline="") as fh:
                w = csv.writer(fh)
                if new:
                    w.writerow(EVAL_LOG_COLUMNS)
                w.writerow(
                    [
                        self.num_timesteps,
                        f"{time.perf_counter() - self.t_start:.2f}",
                        f"{rewards.mean():.6f}",
                        f"{rewards.std():.6f}",
                        f"{float(np.mean(self._episode_errors)):.6f}",
                        self._terminated,
                    ]
                )
        return ok


class SaveBestCallback(BaseCallback):
    """Called by EvalCallback on a new best evaluation: save ``best_model`` (+ statistics
    and metadata)."""

    def __init__(self, save: Any, path: str):
        super().__init__()
        self.save, self.path = save, path

    def _on_step(self) -> bool:
        self.save(Path(self.path) / "best_model")
        return True


class MetaCheckpointCallback(CheckpointCallback):
    """SB3's CheckpointCallback (``<prefix>_<steps>_steps.zip`` every ``save_freq`` calls),
    saving through :func:`save_model`: metadata inside the zip and the VecNormalize
    statistics as ``<prefix>_<steps>_steps_vecnormalize.pkl``."""

    def __init__(self, save: Any, save_freq: int, save_path: str, name_prefix: str = "ckpt"):
        super().__init__(save_freq, save_path, name_prefix)
        self.save = save

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save(Path(self._checkpoint_path(extension="zip")))
        return True


class CheckpointReportCallback(BaseCallback):
    """Calls ``report(timesteps, newest_checkpoint_zip)`` once at least ``every`` timesteps
    have passed since its last call and ``folder`` holds a checkpoint (the Ray Tune sweep
    reports each SB3 checkpoint as a Tune checkpoint this way); ``every = 0`` never calls."""

    def __init__(self, folder: str | Path, every: int, report: Any):
        super().__init__()
        self.folder, self.every, self.report = Path(folder), int(every), report
        self.last = 0

    def _on_step(self) -> bool:
        if self.every > 0 and self.num_timesteps - self.last >= self.every:
            ckpts = checkpoint_files(self.folder)
            if ckpts:
                self.last = self.num_timesteps
                self.report(int(self.num_timesteps), ckpts[-1])
        return True


class PlainProgressCallback(BaseCallback):
    """Plain progress lines for logs (where a progress bar shows only at the end): one line
    ``progress: 30% (3072/10240 timesteps, 41 s)`` each time another ``every_percent`` of the
    ``total`` timesteps is done (a resumed run counts its earlier timesteps), printed to
    stdout and flushed.  ``t_start`` is the ``time.perf_counter()`` origin of the time shown."""

    def __init__(self, total: int, every_percent: int = 10, t_start: float | None = None):
        super().__init__()
        self.total, self.every = int(total), int(every_percent)
        self.t_start = time.perf_counter() if t_start is None else t_start
        self.next_percent = self.every

    def _percent_done(self) -> int:
        return int(100 * self.num_timesteps // self.total) if self.total > 0 else 100

    def _on_training_start(self) -> None:
        done = self._percent_done()
        self.next_percent = (done // self.every + 1) * self.every

    def _on_step(self) -> bool:
        done = self._percent_done()
        if done >= self.next_percent:
            print(
                f"progress: {min(done, 100)}% ({self.num_timesteps}/{self.total} timesteps, "
                f"{time.perf_counter() - self.t_start:.0f} s)",
                flush=True,
            )
            self.next_percent = (done // self.every + 1) * self.every
        return True
