"""A second host for network tests: another network namespace joined to this one by a veth pair whose link can be
cut (loss and delay with netem are not offered: this machine's kernel has no sch_netem).

The tests run in a private network namespace already (harness.netns); that one plays the robot PC, the second one
a workstation (or the operator's laptop). Processes are started there with :meth:`SecondHost.command` (``nsenter``
into the namespace). Both sides get an address on the pair and a multicast route over it, so DDS discovery works
across it as across a LAN.

    with SecondHost() as ws:
        p = subprocess.Popen(ws.command(["python", "peer.py"]))
        ws.link_down()   # the cable pulled
        ws.link_up()
"""

from __future__ import annotations

import os
import subprocess
import time
from typing import List, Optional, Sequence

from harness import netns

#: The link's addresses: this namespace (the robot PC) and the second host.
HERE_ADDRESS = "10.78.0.1"
THERE_ADDRESS = "10.78.0.2"
PREFIX_LENGTH = 24
#: How long the second namespace may take to exist (s).
START_TIMEOUT_S = 5.0


def _ip(*args: str, netns_pid: Optional[int] = None) -> None:
    argv = ["ip", *args]
    if netns_pid is not None:
        argv = ["nsenter", f"--net=/proc/{netns_pid}/ns/net", "--", *argv]
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {r.stderr.strip() or r.returncode}")


class SecondHost:
    """Another network namespace linked to this one by the veth pair ``here_interface`` <-> ``there_interface``."""

    def __init__(self, here_interface: str = "ws0", there_interface: str = "lan0",
                 here_address: str = HERE_ADDRESS, there_address: str = THERE_ADDRESS):
        self.here_interface, self.there_interface = here_interface, there_interface
        self.here_address, self.there_address = here_address, there_address
        self._holder: Optional[subprocess.Popen] = None

    @property
    def pid(self) -> int:
        """A process inside the second namespace (it lives as long as this object is entered)."""
        assert self._holder is not None, "SecondHost is not started"
        return self._holder.pid

    def __enter__(self) -> "SecondHost":
        if not netns.inside():
            raise RuntimeError("SecondHost needs the private network namespace (python -m harness.netns -- ...)")
        # As root, or as the user namespace's root (harness.netns): either may make another network namespace.
        self._holder = subprocess.Popen(["unshare", "-n", "sleep", "infinity"])
        ours = os.readlink("/proc/self/ns/net")
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                if os.readlink(f"/proc/{self.pid}/ns/net") != ours:
                    break
            except FileNotFoundError:
                pass
            if self._holder.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"unshare -n did not make a second namespace (exit {self._holder.poll()})")
            time.sleep(0.02)
        try:
            _ip("link", "add", self.here_interface, "type", "veth", "peer", "name", self.there_interface)
            _ip("link", "set", self.there_interface, "netns", str(self.pid))
            _ip("addr", "add", f"{self.here_address}/{PREFIX_LENGTH}", "dev", self.here_interface)
            _ip("link", "set", self.here_interface, "up")
            there = self.pid
            _ip("link", "set", "lo", "up", netns_pid=there)
            _ip("addr", "add", f"{self.there_address}/{PREFIX_LENGTH}", "dev", self.there_interface, netns_pid=there)
            _ip("link", "set", self.there_interface, "up", netns_pid=there)
            _ip("route", "add", "224.0.0.0/4", "dev", self.there_interface, netns_pid=there)
        except Exception:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        subprocess.run(["ip", "link", "del", self.here_interface], capture_output=True)
        if self._holder is not None and self._holder.poll() is None:
            self._holder.kill()
            self._holder.wait(timeout=5)

    def command(self, argv: Sequence[str]) -> List[str]:
        """The argv that runs ``argv`` on the second host."""
        return ["nsenter", f"--net=/proc/{self.pid}/ns/net", "--", *argv]

    def link_down(self) -> None:
        """Cuts the link (this side's end down: nothing passes either way)."""
        _ip("link", "set", self.here_interface, "down")

    def link_up(self) -> None:
        _ip("link", "set", self.here_interface, "up")

