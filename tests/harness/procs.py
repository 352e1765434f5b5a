"""Start the project's executables (single nodes or ``headctl launch FILE``), watch their output, stop them.

Executables are looked up in ``$HEAD_BIN_DIR`` if set, else in ``target/release`` and ``target/debug``
(under ``$CARGO_TARGET_DIR`` if set, and under the repository; the newest build wins). Every process gets the test's
``ROS_DOMAIN_ID`` and ``ROS_LOCALHOST_ONLY=1``, its output (stdout and stderr together) is collected
line by line, and :meth:`Process.stop` sends SIGINT and waits a bounded time before SIGKILL.
"""

from __future__ import annotations

import itertools
import os
import re
import signal as signals
import subprocess
import threading
import time
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Union

from .interfaces import REPO_ROOT

#: How long a process gets after SIGINT before SIGKILL, seconds (DESIGN.md: nodes stop within 1 s).
DEFAULT_STOP_TIMEOUT_S = 3.0
#: ROS 2 domain ids are 0..232 (the ports of 233 and above overflow).
MAX_DOMAIN_ID = 232

#: Domain ids 1-29 belong to the Rust integration tests (cargo test), which run in the same namespace.
#: Domain ids handed to tests: [FIRST_TEST_DOMAIN_ID, FIRST_TEST_DOMAIN_ID + TEST_DOMAIN_IDS).
#: They stay below 100: a domain's discovery port is 7400 + 250 * id, and from id 102 on it falls in
#: Linux's ephemeral port range, where another participant's socket may already hold it.
FIRST_TEST_DOMAIN_ID = 30
TEST_DOMAIN_IDS = 70

_domain_counter = itertools.count((os.getpid() * 7) % TEST_DOMAIN_IDS)


def next_domain_id() -> int:
    """A domain id not used by the previous tests of this run (wraps after TEST_DOMAIN_IDS)."""
    return FIRST_TEST_DOMAIN_ID + next(_domain_counter) % TEST_DOMAIN_IDS


def bin_dirs() -> List[Path]:
    if os.environ.get("HEAD_BIN_DIR"):
        return [Path(os.environ["HEAD_BIN_DIR"])]
    roots = []
    if os.environ.get("CARGO_TARGET_DIR"):
        roots.append(Path(os.environ["CARGO_TARGET_DIR"]))
    roots.append(REPO_ROOT / "target")
    return [r / profile for r in roots for profile in ("release", "debug")]


def find_executable(name: str) -> Optional[Path]:
    """The built executable ``name`` (the newest of the candidates), or None when it is not built.

    The newest wins so that a fresh debug build is not shadowed by a stale release one.
    """
    found = [d / name for d in bin_dirs() if (d / name).is_file() and os.access(d / name, os.X_OK)]
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def ros_env(domain_id: int, extra: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    env = dict(os.environ)
    env.update({
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_LOCALHOST_ONLY": "1",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "RUST_BACKTRACE": "1",
    })
    if extra:
        env.update(extra)
    return env


class Process:
    """A running child process whose output lines are collected as they come."""

    def __init__(self, argv: Sequence[Union[str, Path]], env: Mapping[str, str], name: Optional[str] = None,
                 cwd: Optional[Path] = None, stdin: Optional[int] = subprocess.DEVNULL):
        self.argv = [str(a) for a in argv]
        self.name = name or Path(self.argv[0]).name
        self._lines: List[str] = []
        self._cond = threading.Condition()
        self.started_at = time.monotonic()
        self.popen = subprocess.Popen(
            self.argv, env=dict(env), cwd=str(cwd or REPO_ROOT), stdin=stdin,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace", bufsize=1,
            # Its own process group, so a stray SIGINT at the terminal does not reach it twice and
            # the whole group can be killed if it does not stop.
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, name=f"output of {self.name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._cond:
                self._lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def lines(self) -> List[str]:
        with self._cond:
            return list(self._lines)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def running(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> Optional[int]:
        return self.popen.poll()

    def wait_for_output(self, pattern: str, timeout: float = 10.0) -> re.Match:
        """The first output line matching the regular expression ``pattern``; TimeoutError after ``timeout``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        checked = 0
        with self._cond:
            while True:
                while checked < len(self._lines):
                    m = rx.search(self._lines[checked])
                    checked += 1
                    if m:
                        return m
                if self.popen.poll() is not None and not self._reader.is_alive():
                    raise RuntimeError(
                        f"{self.name} exited with {self.popen.returncode} before printing /{pattern}/:\n"
                        + self._tail()
                    )
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{self.name} did not print /{pattern}/ within {timeout} s:\n" + self._tail())
                self._cond.wait(min(left, 0.1))

    def count_output(self, pattern: str) -> int:
        rx = re.compile(pattern)
        return sum(1 for line in self.lines if rx.search(line))

    def _tail(self, n: int = 40) -> str:
        return "\n".join(f"  | {line}" for line in self._lines[-n:])

    def wait(self, timeout: float) -> int:
        """The exit code; TimeoutError if it is still running after ``timeout``."""
        try:
            code = self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"{self.name} still running after {timeout} s:\n{self._tail()}") from None
        self._reader.join(2.0)
        return code

    def send_signal(self, sig: int = signals.SIGINT) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)

    def stop(self, timeout: float = DEFAULT_STOP_TIMEOUT_S, sig: int = signals.SIGINT) -> tuple[int, float]:
        """SIGINT (or ``sig``), then SIGKILL to the group after ``timeout``; returns (exit code, seconds taken)."""
        t0 = time.monotonic()
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.popen.pid, signals.SIGKILL)
                except ProcessLookupError:
                    pass
                self.popen.wait(5)
        self._reader.join(2.0)
        return self.popen.returncode, time.monotonic() - t0

    def __repr__(self) -> str:
        return f"<Process {self.name} pid={self.pid} rc={self.returncode}>"


class MissingExecutable(RuntimeError):
    pass


class ProcessGroup:
    """The processes of one test; everything still running is stopped by :meth:`stop_all`."""

    def __init__(self, domain_id: int, env: Optional[Mapping[str, str]] = None):
        self.domain_id = domain_id
        self.extra_env = dict(env or {})
        self.processes: List[Process] = []

    def env(self, extra: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
        e = dict(self.extra_env)
        e.update(extra or {})
        return ros_env(self.domain_id, e)

    def start(self, argv: Sequence[Union[str, Path]], name: Optional[str] = None,
              env: Optional[Mapping[str, str]] = None, **kw) -> Process:
        p = Process(argv, self.env(env), name=name, **kw)
        self.processes.append(p)
        return p

    def executable(self, name: str) -> Path:
        exe = find_executable(name)
        if exe is None:
            raise MissingExecutable(f"{name} is not built (looked in {', '.join(map(str, bin_dirs()))})")
        return exe

    def node(self, executable: str, *args: str, ros_args: Sequence[str] = (), name: Optional[str] = None,
             env: Optional[Mapping[str, str]] = None) -> Process:
        """Starts a node executable: ``EXE ARGS --ros-args ROS_ARGS``."""
        argv: List[Union[str, Path]] = [self.executable(executable), *args]
        if ros_args:
            argv += ["--ros-args", *ros_args]
        return self.start(argv, name=name or executable, env=env)

    def launch(self, launch_file: Union[str, Path], *launch_args: str,
               env: Optional[Mapping[str, str]] = None) -> Process:
        """``headctl launch FILE name:=value ...``."""
        return self.start([self.executable("headctl"), "launch", str(launch_file), *launch_args],
                          name=f"launch {Path(launch_file).name}", env=env)

    def run(self, argv: Sequence[Union[str, Path]], timeout: float = 30.0, input: Optional[str] = None,
            env: Optional[Mapping[str, str]] = None) -> subprocess.CompletedProcess:
        """Runs a short command to completion (bounded by ``timeout``)."""
        return subprocess.run([str(a) for a in argv], env=self.env(env), cwd=str(REPO_ROOT), input=input,
                              capture_output=True, text=True, timeout=timeout)

    def headctl(self, *args: str, timeout: float = 30.0, input: Optional[str] = None) -> subprocess.CompletedProcess:
        return self.run([self.executable("headctl"), *args], timeout=timeout, input=input)

    def stop_all(self, timeout: float = DEFAULT_STOP_TIMEOUT_S) -> None:
        for p in reversed(self.processes):
            p.stop(timeout)
