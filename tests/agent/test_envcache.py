"""Building environments on several threads and the on-disk cache: the same numbers as the plain
build, whatever the files on disk hold and however many processes build at once."""

from __future__ import annotations

import functools
import hashlib
import json
import mmap
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from agent import SUITE, ConfigError, _environment, _envstore, make_environment
from agent._environment import build_environment, clear_cache, parse_name, prepare_environments

SEED = 31
"""A suite seed no other test uses: every build here starts from an empty cache."""


def assert_plain(env, name: str, seed: int = SEED, draw: int = 0) -> None:
    """`env` holds exactly what the plain, uncached build of (name, seed, draw) holds."""
    assert (env.name, env.seed, env.draw) == (name, seed, draw)
    assert env.satisfaction.flags.c_contiguous
    for array in (env.satisfaction, env.pref_ids, env.grid):  # the grid rebuilt on demand
        assert not array.flags.writeable
    assert digest(env) == plain_digest(name, seed, draw)


def digest(env) -> tuple:
    """The seeds, and dtype, shape and SHA-1 of each array: equal digests, equal bits."""
    return (env.env_seed, env.agent_seed) + tuple(
        (a.dtype.str, a.shape, hashlib.sha1(np.ascontiguousarray(a)).hexdigest())
        for a in (env.satisfaction, env.pref_ids, env.grid))


@functools.cache
def plain_digest(name: str, seed: int, draw: int) -> tuple:
    return digest(build_environment(name, seed, draw))


def is_mapped(array: np.ndarray) -> bool:
    """Whether `array` views a memory-mapped file (rather than memory of its own)."""
    base = array
    while isinstance(base, np.ndarray):
        base = base.base
    return isinstance(base, memoryview) and isinstance(base.obj, mmap.mmap)


def key_of(name: str, draw: int = 0, seed: int = SEED) -> dict:
    side, magnitudes = parse_name(name)
    return _envstore.meta(name, seed, draw, side, magnitudes,
                          *_environment.derive_seeds(seed, draw, side, magnitudes))


def valid(cache, name: str, draw: int = 0, seed: int = SEED) -> bool:
    return _envstore.load(cache, key_of(name, draw, seed)) is not None


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache directory of this test's own, and no environment in memory."""
    directory = tmp_path / "envs"
    monkeypatch.setenv(_envstore.ENV_VAR, str(directory))
    monkeypatch.setattr(_environment, "_UNSTORED", set())  # warnings not yet given
    clear_cache()
    yield directory
    clear_cache()


@pytest.mark.parametrize("mode", ["cache-on", "cache-off"])
def test_parallel_build_equals_the_plain_build(cache, monkeypatch, mode):
    if mode == "cache-off":
        monkeypatch.setenv(_envstore.ENV_VAR, "off")
    prepare_environments(SUITE, seed=SEED, draws=[0, 1])
    for draw in (0, 1):
        for name in SUITE:
            env = make_environment(name, seed=SEED, draw=draw)
            assert is_mapped(env.satisfaction) == (mode == "cache-on")  # the file just written
            assert_plain(env, name, draw=draw)
    assert cache.exists() == (mode == "cache-on")


def test_a_fresh_process_maps_the_files_instead_of_building(cache):
    prepare_environments(SUITE, seed=SEED, draws=[0])
    files = sorted(p.name for p in cache.iterdir())
    assert files == sorted(f"s{SEED}-d0-{n}.env" for n in SUITE)
    stamps = {p.name: p.stat().st_ino for p in cache.iterdir()}  # a rewrite is a new file
    for name in SUITE:
        side, m = parse_name(name)
        assert (cache / f"s{SEED}-d0-{name}.env").stat().st_size == _envstore.file_size(side, m)
    clear_cache()  # as a new process would start
    prepare_environments(SUITE, seed=SEED, draws=[0])
    for name in SUITE:
        env = make_environment(name, seed=SEED)
        assert is_mapped(env.satisfaction)
        assert_plain(env, name)
    assert stamps == {p.name: p.stat().st_ino for p in cache.iterdir()}  # nothing rewritten


def _flip_a_data_byte(path):
    data = bytearray(path.read_bytes())
    data[_envstore.HEADER_SIZE + len(data) // 3] ^= 0x01
    path.write_bytes(bytes(data))


def _rewrite_header(path, **changes):
    data = path.read_bytes()
    header = json.loads(data[len(_envstore.MAGIC):_envstore.HEADER_SIZE]) | changes
    path.write_bytes(_envstore._header_bytes(header) + data[_envstore.HEADER_SIZE:])


DAMAGES = {
    "flipped-bit": _flip_a_data_byte,
    "truncated": lambda p: p.write_bytes(p.read_bytes()[:-8]),
    "empty": lambda p: p.write_bytes(b""),
    "garbage": lambda p: p.write_bytes(os.urandom(p.stat().st_size)),
    "other-format": lambda p: _rewrite_header(p, format=_envstore.FORMAT_VERSION + 1),
    "other-build": lambda p: _rewrite_header(p, build="numpy 0.0"),
    "other-draw": lambda p: p.write_bytes(p.with_name(f"s{SEED}-d1-ES100M20.env").read_bytes()),
    "other-crc": lambda p: _rewrite_header(p, crc32=1234),
}


@pytest.mark.parametrize("damage", DAMAGES.values(), ids=DAMAGES.keys())
def test_a_damaged_or_foreign_file_is_rebuilt(cache, damage):
    for draw in (0, 1):
        make_environment("ES100M20", seed=SEED, draw=draw)
    path = cache / f"s{SEED}-d0-ES100M20.env"
    damage(path)
    damaged = path.stat().st_ino
    assert not valid(cache, "ES100M20")
    clear_cache()
    assert_plain(make_environment("ES100M20", seed=SEED), "ES100M20")
    assert path.stat().st_ino != damaged and valid(cache, "ES100M20")  # built and written again
    clear_cache()
    assert is_mapped(make_environment("ES100M20", seed=SEED).satisfaction)


def test_a_damaged_file_among_many_is_rebuilt_by_prepare(cache):
    prepare_environments(SUITE, seed=SEED, draws=[0])
    _flip_a_data_byte(cache / f"s{SEED}-d0-ES200M100.env")
    clear_cache()
    prepare_environments(SUITE, seed=SEED, draws=[0])
    for name in SUITE:
        assert valid(cache, name)
        assert_plain(make_environment(name, seed=SEED), name)


_PREPARE = textwrap.dedent("""
    import sys
    from agent import SUITE
    from agent._environment import prepare_environments
    prepare_environments(SUITE, seed=int(sys.argv[1]), draws=[0])
""")


def test_concurrent_builders_of_the_same_draws_leave_valid_files(cache):
    """Three processes (each building on two threads) fill one empty cache at once."""
    env = os.environ | {_envstore.ENV_VAR: str(cache)}
    procs = [subprocess.Popen([sys.executable, "-c", _PREPARE, str(SEED)], env=env,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 3, errors
    assert not any("Warning" in e for e in errors), errors
    assert sorted(p.name for p in cache.iterdir()) == sorted(
        f"s{SEED}-d0-{n}.env" for n in SUITE)  # no temporary file left
    for name in SUITE:
        assert valid(cache, name)
        env = make_environment(name, seed=SEED)
        assert is_mapped(env.satisfaction)
        assert_plain(env, name)


def test_an_unwritable_cache_warns_once_and_builds_in_memory(tmp_path, monkeypatch, cache):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv(_envstore.ENV_VAR, str(tmp_path / "file" / "envs"))  # under a file
    with pytest.warns(RuntimeWarning, match=r"environment cache .*not written") as caught:
        prepare_environments(SUITE, seed=SEED, draws=[0])  # on several threads
        make_environment("ES20M5", seed=SEED, draw=5)  # in this process
    assert len([w for w in caught if "not written" in str(w.message)]) == 1  # once
    for name in SUITE:
        assert_plain(make_environment(name, seed=SEED), name)


def test_too_little_free_space_writes_nothing(cache, monkeypatch):
    monkeypatch.setattr(_envstore, "DISK_RESERVE", 1 << 62)  # more than any disk has
    with pytest.warns(RuntimeWarning, match="GiB free on its disk"):
        prepare_environments(SUITE, seed=SEED, draws=[0])
    assert list(cache.iterdir()) == []
    for name in SUITE:
        assert_plain(make_environment(name, seed=SEED), name)


_CUT_SHORT = textwrap.dedent("""
    import resource, signal, sys, warnings
    from agent import SUITE, make_environment
    from agent._environment import build_environment, prepare_environments
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # so that a write past the limit fails (EFBIG)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))  # files of 1 MiB at most
    seed = int(sys.argv[1])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prepare_environments(SUITE, seed=seed, draws=[0])
    assert any("not written" in str(w.message) for w in caught), caught
    for name in SUITE:
        env, fresh = make_environment(name, seed=seed), build_environment(name, seed, 0)
        assert (env.satisfaction == fresh.satisfaction).all()
        assert (env.pref_ids == fresh.pref_ids).all()
""")


def test_a_write_cut_short_leaves_no_file(cache):
    """Writes that fail midway (here at a 1 MiB file-size limit, as a full disk would) leave
    neither a file nor a temporary behind; the small environments are still cached."""
    env = os.environ | {_envstore.ENV_VAR: str(cache)}
    done = subprocess.run([sys.executable, "-c", _CUT_SHORT, str(SEED)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    small = [n for n in SUITE if _envstore.file_size(*parse_name(n)) <= 1 << 20]
    assert small and len(small) < len(SUITE)
    assert sorted(p.name for p in cache.iterdir()) == sorted(f"s{SEED}-d0-{n}.env" for n in small)
    assert all(valid(cache, n) for n in small)


def test_cache_off_writes_nothing(tmp_path, monkeypatch, cache):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(_envstore.ENV_VAR, "off")
    prepare_environments(SUITE, seed=SEED, draws=[0])
    make_environment("ES20M5", seed=SEED, draw=3)
    assert list(tmp_path.iterdir()) == []
    assert_plain(make_environment("ES200M100", seed=SEED), "ES200M100")


@pytest.mark.parametrize("value", [None, "off", "OFF", "0", ""],
                         ids=["unset", "off", "OFF", "0", "empty"])
def test_cache_directory_setting(monkeypatch, value):
    if value is None:
        monkeypatch.delenv(_envstore.ENV_VAR, raising=False)
        assert _envstore.cache_dir() == _envstore.default_dir()
    else:
        monkeypatch.setenv(_envstore.ENV_VAR, value)
        assert _envstore.cache_dir() is None


def test_default_location_is_the_user_cache_folder(tmp_path, monkeypatch, cache):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))  # what platformdirs reads here
    monkeypatch.delenv(_envstore.ENV_VAR)
    make_environment("ES20M5", seed=SEED)
    folder = tmp_path / "xdg" / "gw-tune" / "envs"
    assert [p.name for p in folder.iterdir()] == [f"s{SEED}-d0-ES20M5.env"]


@pytest.mark.parametrize("value, size", [(None, 4 << 30), ("4GiB", 4 << 30), ("500MB", 500 * 10**6),
                                         ("1000", 1000), ("0", 0), ("1.5 GiB", 3 << 29)])
def test_cache_size_setting(monkeypatch, value, size):
    if value is None:
        monkeypatch.delenv(_envstore.SIZE_VAR, raising=False)
    else:
        monkeypatch.setenv(_envstore.SIZE_VAR, value)
    assert _envstore.size_limit() == size


@pytest.mark.parametrize("value", ["lots", "-1GB", "4 parsecs", "nan"])
def test_bad_cache_size_is_a_config_error_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv(_envstore.SIZE_VAR, value)
    with pytest.raises(ConfigError, match=r"GW_TUNE_ENV_CACHE_SIZE: must be a size"):
        _envstore.size_limit()


def test_the_cache_keeps_within_its_cap_least_recently_used_first(cache, monkeypatch):
    one_draw = sum(_envstore.file_size(*parse_name(n)) for n in SUITE)
    monkeypatch.setenv(_envstore.SIZE_VAR, str(2 * one_draw))
    prepare_environments(SUITE, seed=SEED, draws=[0])
    prepare_environments(SUITE, seed=SEED, draws=[1])
    clear_cache()
    prepare_environments(SUITE, seed=SEED, draws=[0])  # used again: now the newest
    clear_cache()
    prepare_environments(SUITE, seed=SEED, draws=[2])  # over the cap: draw 1 goes
    files = {p.name for p in cache.iterdir()}
    assert {int(n.split("-")[1][1:]) for n in files} == {0, 2}
    assert sum(p.stat().st_size for p in cache.iterdir()) <= 2 * one_draw
    for draw in (0, 2):  # what stayed is still valid
        assert all(valid(cache, name, draw) for name in SUITE)


def test_a_zero_cap_keeps_no_file_but_builds_correctly(cache, monkeypatch):
    monkeypatch.setenv(_envstore.SIZE_VAR, "0")
    prepare_environments(SUITE, seed=SEED, draws=[0, 1])
    assert list(cache.iterdir()) == []
    for name in SUITE:
        assert_plain(make_environment(name, seed=SEED, draw=1), name, draw=1)


def test_stale_temporaries_are_removed_and_fresh_ones_kept(cache):
    cache.mkdir()
    stale, fresh = cache / ".tmp-stale.env", cache / ".tmp-fresh.env"
    for path in (stale, fresh):
        path.write_bytes(b"half a file")
    old = time.time() - _envstore.STALE_SECONDS - 60
    os.utime(stale, (old, old))
    prepare_environments(["ES20M5"], seed=SEED, draws=[0])
    assert not stale.exists() and fresh.exists()


def test_a_builder_replaces_a_file_and_never_rewrites_it_in_place(cache):
    """A process that mapped a file reads on while another process stores the same environment
    (rewriting in place could truncate the pages under it: SIGBUS)."""
    make_environment("ES100M5", seed=SEED)  # built and stored
    clear_cache()
    mapped = make_environment("ES100M5", seed=SEED)
    assert is_mapped(mapped.satisfaction)
    path = cache / f"s{SEED}-d0-ES100M5.env"
    inode = path.stat().st_ino
    _envstore.save(build_environment("ES100M5", SEED, 0, with_grid=False), cache)
    assert path.stat().st_ino != inode
    assert_plain(mapped, "ES100M5")
    assert valid(cache, "ES100M5")


def test_the_main_command_and_validate_leave_the_cache_within_its_cap(tmp_path, monkeypatch,
                                                                      cli):
    import yaml

    from tests.tuning.conftest import TINY

    cache, cap = tmp_path / "envs", 300_000  # the tiny suite's draw: ~80 KB; the test's: 200
    monkeypatch.setenv(_envstore.ENV_VAR, str(cache))
    monkeypatch.setenv(_envstore.SIZE_VAR, str(cap))
    clear_cache()
    study = tmp_path / "capped.yaml"
    study.write_text(yaml.safe_dump({**TINY, "name": "capped"}))
    storage = str(tmp_path / "s.journal")
    code, out, err = cli("--study", study, "--trials", 4, "--storage", storage, "-q")
    assert code == 0, err
    assert sum(p.stat().st_size for p in cache.iterdir()) <= cap
    code, _, err = cli("validate", "--study", "capped", "--storage", storage, "--draws", 30,
                       "--seed", 7, "-q")
    assert code == 0, err
    assert 0 < sum(p.stat().st_size for p in cache.iterdir()) <= cap
    clear_cache()


def test_a_bad_cache_size_is_one_line_exit_2(monkeypatch, cli):
    monkeypatch.setenv(_envstore.SIZE_VAR, "lots")
    clear_cache()
    code, out, err = cli("simulate", "--params", "paper-final", "--draws", 2, "--envs", "ES20M5")
    assert code == 2 and out == ""
    assert err.strip().splitlines()[-1] == (
        "Error: GW_TUNE_ENV_CACHE_SIZE: must be a size such as 4GiB, 500MB or 1000000000 (bytes), "
        "got 'lots'")
    assert sum(line.startswith("Error") for line in err.splitlines()) == 1
