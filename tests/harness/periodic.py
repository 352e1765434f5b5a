"""A test peer that publishes every period in a thread of its own (a controller, an operator's estop), as a
context manager: started on entry, stopped on exit; `running = False` pauses it (a lost link, a dead process)."""
from __future__ import annotations

import threading


class Periodic:
    """Subclasses implement `tick()`; it is called every `period_s` while `running`."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.running = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def tick(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=2)

    def _run(self):
        while not self._stop.is_set():
            if self.running:
                self.tick()
            self._stop.wait(self.period_s)
