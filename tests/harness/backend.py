"""Picks the DDS backend: rclpy when it can be imported (a ROS 2 install), else Cyclone DDS.

``HEAD_HARNESS_BACKEND=cyclonedds`` or ``=rclpy`` forces one. Both offer the interface of
:class:`harness.dds.Client`.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Optional


def rclpy_available() -> bool:
    return importlib.util.find_spec("rclpy") is not None


def client(domain_id: Optional[int] = None):
    choice = os.environ.get("HEAD_HARNESS_BACKEND", "").lower()
    if choice not in ("", "cyclonedds", "rclpy"):
        raise ValueError(f"HEAD_HARNESS_BACKEND={choice!r}: use cyclonedds or rclpy")
    if choice == "rclpy" or (choice == "" and rclpy_available()):
        from .rclpy_backend import Client as RclpyClient

        return RclpyClient(domain_id)
    from .dds import Client

    return Client(domain_id)
