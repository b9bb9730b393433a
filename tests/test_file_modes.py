"""Files written atomically honour the umask (issue 13, item 13): exact maps saved by
``VelocityMap.save``, the disk cache (a shared ``VIBROBOT_CACHE_DIR``) and ``vibrobot map
--out`` (tests/test_map_ray.py) are ``0666 & ~umask``, not mkstemp's ``0600``."""

from __future__ import annotations

import os
import stat
import warnings

import pytest

from vibrobot_env.exact_map import exact_velocity_map, load_velocity_map
from vibrobot_env.params import VibroParams


@pytest.fixture(params=[0o022, 0o002], ids=["umask022", "umask002"])
def umask(request):
    old = os.umask(request.param)
    try:
        yield request.param
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_create_temp_file_honours_the_umask(tmp_path, umask):
    from vibrobot_env.files import create_temp_file

    fd, path = create_temp_file(tmp_path, prefix="x.", suffix=".tmp")
    os.close(fd)
    assert path.parent == tmp_path and path.name.startswith("x.") and path.name.endswith(".tmp")
    assert mode(path) == 0o666 & ~umask


def test_saved_map_honours_the_umask(tmp_path, umask):
    vmap = exact_velocity_map()  # the packaged prototype map
    path = tmp_path / "shared" / "map.npz"
    vmap.save(path)
    assert mode(path) == 0o666 & ~umask
    assert load_velocity_map(path).meta["key"] == vmap.meta["key"]
    assert [p.name for p in path.parent.iterdir()] == ["map.npz"]  # no temporary left


def test_disk_cache_file_honours_the_umask(tmp_path, umask, monkeypatch):
    import vibrobot_env.exact_map.cache as cache

    proto = exact_velocity_map()
    # the measurement itself is not under test: return the packaged map at once
    monkeypatch.setattr(cache, "compute_velocity_map", lambda *a, **kw: proto)
    monkeypatch.setenv("VIBROBOT_CACHE_DIR", str(tmp_path / "cache"))
    cache.clear_memory_cache()
    other = VibroParams(eps=0.05, alpha=0.4, beta=4.0, delta=1.0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            exact_velocity_map(other)
    finally:
        cache.clear_memory_cache()
    files = list((tmp_path / "cache").rglob("*.npz"))
    assert len(files) == 1 and mode(files[0]) == 0o666 & ~umask
