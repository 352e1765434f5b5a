"""tests/sim/fetch_policy.py: the pinned wheel hash is checked before anything is unpacked, each unpacked network is
checked against its own pinned hash, and the cache the setup fetched carries exactly those files."""
from __future__ import annotations

import subprocess
import sys
import zipfile

import pytest

import fetch_policy as F
from headsim.model import SIM_DIR


def _fake_wheel(path, contents=b"not the pinned network"):
    with zipfile.ZipFile(path, "w") as zf:
        for name in F.POLICY_SHA256:
            zf.writestr(F.POLICY_PREFIX + name, contents)
    return path


def test_a_tampered_wheel_is_refused_before_anything_is_unpacked(tmp_path):
    wheel = _fake_wheel(tmp_path / F.WHEEL_FILE)
    cache = tmp_path / "cache"
    r = subprocess.run([sys.executable, str(SIM_DIR / "fetch_policy.py"), "--wheel", str(wheel), "--cache-dir",
                        str(cache)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "sha256" in r.stderr and "nothing unpacked" in r.stderr
    assert not cache.exists() and not (tmp_path / "cache.partial").exists()


def test_an_unpacked_network_with_the_wrong_hash_leaves_the_cache_as_it_was(tmp_path):
    wheel = _fake_wheel(tmp_path / "other.whl")
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "keep.txt").write_text("old cache")
    with pytest.raises(F.HashMismatch, match="sha256"):
        F.unpack(wheel, cache)
    assert [p.name for p in cache.iterdir()] == ["keep.txt"]
    assert not (tmp_path / "cache.partial").exists()


def test_the_fetched_policies_carry_the_pinned_hashes():
    cache = F.DEFAULT_CACHE
    if not (cache / F.STAMP_NAME).is_file():
        pytest.skip(f"no policy cache in {cache}: run `python tests/sim/fetch_policy.py`")
    for name, pinned in F.POLICY_SHA256.items():
        assert F.sha256_of(cache / name) == pinned, name
    assert sorted(p.name for p in cache.iterdir()) == sorted([*F.POLICY_SHA256, F.STAMP_NAME, F.LICENSE_NAME])
    assert F.WHEEL_SHA256 in (cache / F.STAMP_NAME).read_text()
    note = (cache / F.LICENSE_NAME).read_text()
    assert "Apache License, Version 2.0" in note and "amazon-far/holosoma" in note
    # Idempotent: a current cache is left alone (no download).
    r = subprocess.run([sys.executable, str(SIM_DIR / "fetch_policy.py")], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "is current" in r.stdout
