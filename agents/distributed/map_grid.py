"""The exact steady-state map over a parameter grid, computed as Ray tasks.

Design notes and rationale: docs/agents_design.md, section ``agents/distributed/map_grid.py``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from vibrobot_env.errors import UserInputError
from vibrobot_env.exact_map import (
    FORMAT_VERSION,
    MapSettings,
    VelocityMap,
    cache_file_path,
    compute_velocity_map,
    grid_sha256,
    load_velocity_map,
    map_key,
    resolve_grid,
)
from vibrobot_env.params import VibroParams

__all__ = [
    "INDEX_FILE",
    "MapJob",
    "MapProgress",
    "check_num_cpus",
    "compute_map_grid",
    "init_ray",
    "load_map_grid",
    "map_jobs",
]

INDEX_FILE = "index.json"
SCHEMA_VERSION = 1


class MapJob:
    """One (Delta, eps) pair: its parameters, cache key and output file."""

    def __init__(
        self, delta: float, eps: float, base: VibroParams, grid: np.ndarray, settings: MapSettings, out: Path
    ):
        self.delta, self.eps = float(delta), float(eps)
        self.params = VibroParams(eps=self.eps, alpha=base.alpha, beta=base.beta, delta=self.delta)
        self.key = map_key(self.params, grid, settings)
        self.path = cache_file_path(self.key, out)

    def done(self) -> VelocityMap | None:
        """The map already in the output folder, if it is there and matches."""
        if not self.path.exists():
            return None
        try:
            vmap = load_velocity_map(self.path)
        except ValueError:
            return None
        return vmap if vmap.meta.get("key") == self.key else None


def _values(values: Any, name: str) -> list[float]:
    out = [float(v) for v in np.atleast_1d(np.asarray(values, dtype=np.float64))]
    if not out or not all(math.isfinite(v) and v > 0.0 for v in out):
        raise UserInputError(f"{name} must be a non-empty list of positive numbers, got {values!r}")
    if len(set(out)) != len(out):
        raise UserInputError(f"{name} has duplicates: {out}")
    return out


def map_jobs(
    deltas: Any,
    eps: Any,
    out_dir: str | os.PathLike[str],
    base: VibroParams | None = None,
    grid: Any = None,
    n_phi: int | None = None,
    settings: MapSettings | None = None,
) -> tuple[list[MapJob], np.ndarray, MapSettings]:
    """The jobs of a grid, Delta-major.  Raises ``ValueError`` listing every (Delta, eps)
    pair whose plant is invalid (e.g. the bodies would lift off, eq. 9)."""
    base = VibroParams.prototype() if base is None else base
    settings = MapSettings() if settings is None else settings
    g = resolve_grid(grid, n_phi)
    deltas, eps = _values(deltas, "deltas"), _values(eps, "eps")
    out = Path(out_dir)
    jobs, bad = [], []
    for d in deltas:
        for e in eps:
            try:
                jobs.append(MapJob(d, e, base, g, settings, out))
            except ValueError as err:
                bad.append(f"(Delta={d:g}, eps={e:g}): {err}")
    if bad:
        raise UserInputError("invalid plant for " + "; ".join(bad))
    return jobs, g, settings


def _task(params: dict[str, float], grid: list[float], settings: dict[str, Any]) -> VelocityMap:
    """The body of one Ray task (warnings about non-converged nodes are kept in the map's
    ``converged``/``unique`` arrays)."""
    import warnings

    import numba

    # one thread per task (the task holds one CPU): numba's OpenMP pool would otherwise
    # spin on cores that the other tasks hold
    numba.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return compute_velocity_map(
            VibroParams(**params), grid=np.asarray(grid), settings=MapSettings(**settings)
        )


def _entry(job: MapJob, vmap: VelocityMap, out: Path) -> dict[str, Any]:
    return {
        "delta": job.delta,
        "eps": job.eps,
        "file": str(job.path.relative_to(out)),
        "key": job.key,
        "v_min": vmap.v_min,
        "v_max": vmap.v_max,
        "converged": int(vmap.converged.sum()),
        "unique": int(vmap.unique.sum()),
        "n_nodes": int(vmap.converged.size),
        "compute_seconds": float(vmap.meta.get("compute_seconds", math.nan)),
    }


def _write_index(
    out: Path,
    base: VibroParams,
    deltas: list[float],
    eps: list[float],
    grid: np.ndarray,
    settings: MapSettings,
    entries: dict[str, Any],
    jobs: list[MapJob],
    wall: float,
) -> Path:
    index = {
        "schema": "vibrobot-map-grid",
        "schema_version": SCHEMA_VERSION,
        "format_version": FORMAT_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "base": {"alpha": base.alpha, "beta": base.beta},
        "deltas": deltas,
        "eps": eps,
        "n_phi": int(grid.size),
        "grid_sha256": grid_sha256(grid),
        "settings": asdict(settings),
        "complete": all(j.key in entries for j in jobs),
        "wall_time_s": round(wall, 2),
        "maps": [entries[j.key] for j in jobs if j.key in entries],
    }
    path = out / INDEX_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, path)
    return path


def check_num_cpus(address: str | None, num_cpus: Any, needed: float = 1) -> None:
    """``ValueError`` unless a local Ray instance (no ``address``) gets at least ``needed``
    (>= 1) CPUs: with fewer, the tasks that ask for them wait forever.  ``num_cpus`` None
    lets Ray count the machine's cores.  Called before Ray starts."""
    if address or num_cpus is None:
        return
    if isinstance(num_cpus, bool) or not isinstance(num_cpus, int | np.integer) or num_cpus < 1:
        raise UserInputError(
            f"the number of CPUs of the local Ray instance (--num-cpus) must be "
            f"an integer >= 1, got {num_cpus!r}"
        )
    if num_cpus < needed:
        raise UserInputError(
            f"--num-cpus {num_cpus} is less than the {needed:g} CPU(s) each task needs: nothing could run"
        )


def init_ray(address: str | None, num_cpus: int | None) -> None:
    """Join the Ray cluster at ``address``, or start a local instance with ``num_cpus``
    (no dashboard, 256 MiB object store); nothing if Ray is already initialised.
    ``ValueError`` for ``num_cpus`` < 1 (:func:`check_num_cpus`)."""
    # deferred: Ray (ray extra) is optional
    import ray

    check_num_cpus(address, num_cpus)

    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address:
        ray.init(address=address, include_dashboard=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, object_store_memory=256 * 2**20)


class MapProgress:
    """The progress of a map grid on ``stream`` (default stderr): a tqdm bar on a terminal;
    otherwise (a log file, a pipe, a batch job) one line per finished map, which a log
    keeps readable (a bar's carriage returns would leave one long line)."""

    def __init__(self, total: int, done: int = 0, stream: Any = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.total, self.done = total, done
        self.t0 = time.perf_counter()
        self.bar = None
        isatty = getattr(self.stream, "isatty", None)
        if isatty is not None and isatty():
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=total, initial=done, unit="map", desc="exact map (Delta, eps)", file=self.stream
            )
        else:
            self._line(f"{total} (Delta, eps) pair(s), {done} already in the output folder")

    def _line(self, text: str) -> None:
        print(f"exact map: {text}", file=self.stream, flush=True)

    def update(self, label: str, failed: bool = False) -> None:
        """One more map finished (``failed``: its task failed after its retries)."""
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(label + (" failed" if failed else ""))
            self.bar.update(1)
        else:
            status = "failed" if failed else "done"
            self._line(f"{self.done}/{self.total} {label} {status} ({time.perf_counter() - self.t0:.0f} s)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_map_tasks(
    todo: list[MapJob],
    grid: np.ndarray,
    settings: MapSettings,
    finished: Any,
    bar: MapProgress | None,
) -> None:
    """Run one Ray task per job (Ray initialised); ``finished(job, map)`` as each one ends.  A
    task that fails after Ray's retries is warned about and left out."""
    # deferred: Ray (ray extra) is optional
    import ray

    remote = ray.remote(num_cpus=1, max_retries=2)(_task)
    grid_ref = ray.put(grid.tolist())
    settings_d = asdict(settings)
    pending = {}
    for job in todo:
        params = {
            "eps": job.params.eps,
            "alpha": job.params.alpha,
            "beta": job.params.beta,
            "delta": job.params.delta,
        }
        pending[remote.remote(params, grid_ref, settings_d)] = job
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            job = pending.pop(ref)
            label = f"Delta={job.delta:g} eps={job.eps:g}"
            try:
                vmap = ray.get(ref)
            except ray.exceptions.RayError as err:  # after its retries
                lines = [ln for ln in str(err).splitlines() if ln.strip()]
                warnings.warn(
                    f"map task (Delta={job.delta:g}, eps={job.eps:g}) failed: "
                    f"{lines[-1] if lines else type(err).__name__}",
                    RuntimeWarning,
                    stacklevel=3,
                )
                if bar is not None:
                    bar.update(label, failed=True)
                continue
            finished(job, vmap)
            if bar is not None:
                bar.update(label)


def compute_map_grid(
    deltas: Any,
    eps: Any,
    out_dir: str | os.PathLike[str],
    base: VibroParams | None = None,
    grid: Any = None,
    n_phi: int | None = None,
    settings: MapSettings | None = None,
    address: str | None = None,
    num_cpus: int | None = 2,
    progress: bool = True,
) -> dict[str, Any]:
    """Compute the maps of every (Delta, eps) pair as Ray tasks into ``out_dir``; returns
    the index (docs/agents_design.md, section ``agents/distributed/map_grid.py``).

    ``address`` joins a running Ray cluster (``"auto"``, ``"HOST:6379"``); otherwise a local
    Ray instance with ``num_cpus`` CPUs is started (unless Ray is already initialised).
    ``progress`` shows the progress over the pairs (:class:`MapProgress`: a bar on a
    terminal, lines in a log).  A task that fails (after Ray's
    retries) is warned about and left out: the index then has ``complete: false``.
    """
    check_num_cpus(address, num_cpus)
    t0 = time.perf_counter()
    base = VibroParams.prototype() if base is None else base
    jobs, g, settings = map_jobs(deltas, eps, out_dir, base, grid, n_phi, settings)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    deltas_l, eps_l = _values(deltas, "deltas"), _values(eps, "eps")
    entries: dict[str, Any] = {}
    todo = []
    for job in jobs:
        vmap = job.done()
        if vmap is not None:
            entries[job.key] = _entry(job, vmap, out)
        else:
            todo.append(job)

    bar = MapProgress(len(jobs), len(jobs) - len(todo)) if progress else None
    try:
        if todo:
            init_ray(address, num_cpus)

            def finished(job: MapJob, vmap: VelocityMap) -> None:
                vmap.save(job.path)
                entries[job.key] = _entry(job, vmap, out)
                _write_index(out, base, deltas_l, eps_l, g, settings, entries, jobs, time.perf_counter() - t0)

            run_map_tasks(todo, g, settings, finished, bar)
    finally:
        if bar is not None:
            bar.close()
        _write_index(out, base, deltas_l, eps_l, g, settings, entries, jobs, time.perf_counter() - t0)
    return json.loads((out / INDEX_FILE).read_text())


def load_map_grid(out_dir: str | os.PathLike[str]) -> tuple[dict[str, Any], list[VelocityMap]]:
    """Read ``index.json`` and every map it lists (in its order)."""
    out = Path(out_dir)
    try:
        index = json.loads((out / INDEX_FILE).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UserInputError(f"{str(out)!r} holds no readable {INDEX_FILE}: {err}") from None
    return index, [load_velocity_map(out / m["file"]) for m in index["maps"]]
