"""Helpers shared by the bag tests (imported with this folder on sys.path)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path


def run(argv, timeout=120, check=True, env=None) -> subprocess.CompletedProcess:
    r = subprocess.run([str(a) for a in argv], capture_output=True, text=True, timeout=timeout, env=env)
    if check and r.returncode != 0:
        raise AssertionError(f"{argv} exited {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}")
    return r


def write_sample(example, path: Path, compression: str = "none") -> list:
    argv = [example("write_sample_bag"), path] + (["zstd"] if compression == "zstd" else [])
    return json.loads(run(argv).stdout)
