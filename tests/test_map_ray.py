"""``vibrobot map`` (agents.distributed.map_grid): the exact map over (Delta, eps) as Ray tasks, in the
package's file format; and ``import vibrobot_env`` stays free of Ray."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("ray")

from conftest import ROOT

from agents.distributed.map_grid import map_jobs
from vibrobot_env.exact_map import (
    MapSettings,
    compute_velocity_map,
    exact_velocity_map,
    load_velocity_map,
)
from vibrobot_env.params import VibroParams

SETTINGS = MapSettings(check_uniqueness=False, max_periods=150)
N_PHI = 5
FIELDS = (
    "phi0_grid",
    "velocity_grid",
    "amplitude_grid",
    "settle_time",
    "converge_time",
    "converged",
    "residual",
    "tolerance",
    "unique",
    "stuck_fraction",
    "switches_per_period",
)


def test_import_vibrobot_env_imports_no_ray():
    code = (
        "import sys, vibrobot_env, vibrobot_env.exact_map, agents.distributed.sweep, "
        "agents.distributed.map_grid, vibrobot_cli.main\n"
        "vibrobot_cli.main.build_parser()\n"
        "bad = sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.'))\n"
        "assert not bad, bad\n"
        "print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_invalid_pairs_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"Delta=40.*lift"):
        map_jobs([1.0, 40.0], [0.05], tmp_path, n_phi=N_PHI, settings=SETTINGS)
    with pytest.raises(ValueError, match="deltas"):
        map_jobs([], [0.05], tmp_path)
    with pytest.raises(ValueError, match="eps"):
        map_jobs([1.0], [0.05, -1.0], tmp_path)


@pytest.fixture(scope="module")
def ray_local():
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=128 * 2**20)
    yield ray
    ray.shutdown()


@pytest.mark.ray
def test_map_grid_as_ray_tasks(ray_local, tmp_path):
    from agents.distributed.map_grid import compute_map_grid, load_map_grid

    deltas, eps = [0.8, 1.2], [0.045, 0.0523]
    old_umask = os.umask(0o002)  # a group-shared output folder (issue 13, item 13)
    try:
        index = compute_map_grid(deltas, eps, tmp_path, n_phi=N_PHI, settings=SETTINGS, progress=False)
    finally:
        os.umask(old_umask)
    written = [*(tmp_path / "exact_map").glob("*.npz"), tmp_path / "index.json"]
    assert len(written) == 5
    assert {oct(os.stat(p).st_mode & 0o777) for p in written} == {oct(0o664)}
    assert index["complete"] and len(index["maps"]) == 4 and index["n_phi"] == N_PHI
    assert [(m["delta"], m["eps"]) for m in index["maps"]] == [(d, e) for d in deltas for e in eps]
    index2, maps = load_map_grid(tmp_path)
    assert index2 == index
    proto = VibroParams.prototype()
    for m, vmap in zip(index["maps"], maps, strict=True):
        params = VibroParams(eps=m["eps"], alpha=proto.alpha, beta=proto.beta, delta=m["delta"])
        assert vmap.params == params
        # the same data as the package's own computation, in its file format and cache name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = compute_velocity_map(params, n_phi=N_PHI, settings=SETTINGS)
        assert vmap.meta["key"] == ref.meta["key"] == m["key"]
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(vmap, f), getattr(ref, f), err_msg=f)
        path = tmp_path / m["file"]
        assert path.parent.name == "exact_map" and path.name.startswith("exact_map_v1_")
        cached = exact_velocity_map(params, n_phi=N_PHI, settings=SETTINGS, cache_directory=tmp_path)
        assert cached.meta["created"] == load_velocity_map(path).meta["created"]  # not recomputed
    # a rerun finds every map and computes nothing
    mtimes = {m["file"]: (tmp_path / m["file"]).stat().st_mtime_ns for m in index["maps"]}
    again = compute_map_grid(deltas, eps, tmp_path, n_phi=N_PHI, settings=SETTINGS, progress=False)
    assert again["maps"] == index["maps"]
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in mtimes} == mtimes


@pytest.mark.ray
def test_map_cli(ray_local, tmp_path, capsys):
    from vibrobot_cli.main import main

    out = tmp_path / "m"
    rc = main(
        [
            "map",
            "--delta",
            "0.9:1.1:2",
            "--eps",
            "0.0523",
            "--n-phi",
            str(N_PHI),
            "--max-periods",
            "150",
            "--no-uniqueness",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr()
    assert "2 map(s)" in text.out
    # the progress (not on a terminal): a line per map
    assert "exact map: 2/2 Delta=" in text.err and "Delta=0.9 " in text.err and "Delta=1.1 " in text.err
    index = json.loads((out / "index.json").read_text())
    assert [m["delta"] for m in index["maps"]] == [0.9, 1.1]
    assert (out / "map_grid.png").stat().st_size > 1000
    assert main(["map", "--delta", "1,x", "--out", str(out)]) == 2
