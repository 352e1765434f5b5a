"""Run a command inside a private network namespace with only a multicast-capable loopback.

DDS discovery is multicast; inside the namespace no packet can leave the machine, and runs of the
test suite on one machine cannot see each other. Needs root (or an unprivileged user namespace,
then ``unshare -r -n`` is used).

    python -m harness.netns -- pytest tests/          # as a command
    harness.netns.wrap(["pytest", "tests/"])          # the argv that does it
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from typing import List, Sequence

#: The commands that prepare the loopback inside the namespace (DESIGN.md, "Tests that touch the network").
SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
#: Set inside the namespace so tools and tests can tell (and not nest another one).
MARKER_ENV = "HEAD_NETNS"


def inside() -> bool:
    """True when this process already runs in a namespace made by this module."""
    return os.environ.get(MARKER_ENV) == "1"


def available() -> tuple[bool, str]:
    """Whether a private network namespace can be made here, and why not."""
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return False, f"`{tool}` is not installed (apt-get install util-linux iproute2)"
    r = subprocess.run(wrap(["true"]), capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        return False, f"unshare -n failed: {r.stderr.strip() or r.returncode}"
    return True, ""


def wrap(argv: Sequence[str]) -> List[str]:
    """The argv that runs ``argv`` inside a fresh network namespace with loopback multicast."""
    unshare = ["unshare", "-n"] if os.geteuid() == 0 else ["unshare", "-r", "-n"]
    script = f'{SETUP} && export {MARKER_ENV}=1 && exec "$@"'
    return unshare + ["sh", "-c", script, "netns"] + list(argv)


def main(argv: Sequence[str]) -> int:
    if argv and argv[0] == "--":
        argv = argv[1:]
    if not argv:
        print("usage: python -m harness.netns -- COMMAND [ARGS...]", file=sys.stderr)
        return 2
    if inside():
        os.execvp(argv[0], list(argv))
    os.execvp("unshare", wrap(argv))
    return 127  # not reached


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
