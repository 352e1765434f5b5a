"""The operator view of HEAD rendered from a bag (see tests/e2e/render_operator_view.py and README.md here)."""
from .bagdata import BagError, Snapshot, load  # noqa: F401
from .draw import render  # noqa: F401
