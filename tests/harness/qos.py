"""QoS presets of DESIGN.md, backend-neutral (the DDS and rclpy backends turn them into their own)."""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class QosProfile:
    #: ``reliable`` or ``best_effort``.
    reliability: str = "reliable"
    #: ``volatile`` or ``transient_local``.
    durability: str = "volatile"
    #: Keep-last depth.
    depth: int = 10

    def with_depth(self, depth: int) -> "QosProfile":
        return replace(self, depth=depth)


#: Images and state streams: best effort, keep last few.
SENSOR = QosProfile("best_effort", "volatile", 5)
#: Targets, commands and status: reliable, keep last 1.
RELIABLE = QosProfile("reliable", "volatile", 1)
#: `estop`, `robot_description`: reliable, transient local (late joiners get the last value).
LATCHED = QosProfile("reliable", "transient_local", 1)
#: rmw's default for topics and services (reliable, volatile, keep last 10).
DEFAULT = QosProfile("reliable", "volatile", 10)

#: The simulator's ground truth (links, targets, contacts): reliable with 10 s of history at 30 Hz, so a judge
#: on a loaded machine loses no sample (a best-effort one lost the sample that first reached the goal, and a
#: trial's time to reach moved by a sample or two between runs). Best-effort readers match it as well.
GROUND_TRUTH = QosProfile("reliable", "volatile", 300)

PRESETS = {"sensor": SENSOR, "reliable": RELIABLE, "latched": LATCHED, "default": DEFAULT,
           "ground_truth": GROUND_TRUTH}


def resolve(qos) -> QosProfile:
    """A :class:`QosProfile` from a profile or a preset name."""
    if qos is None:
        return DEFAULT
    if isinstance(qos, QosProfile):
        return qos
    if isinstance(qos, str) and qos in PRESETS:
        return PRESETS[qos]
    raise ValueError(f"unknown QoS {qos!r}; use a QosProfile or one of {sorted(PRESETS)}")
