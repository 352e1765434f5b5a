"""python -m headsim: run the simulator node (tests/ and tests/sim/ are put on sys.path for the harness)."""
import sys
from pathlib import Path

_SIM = Path(__file__).resolve().parents[1]
for path in (_SIM, _SIM.parent):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from headsim.node import main  # noqa: E402

sys.exit(main())
