"""Generation off the main thread: one worker thread per job, the pipeline cached between jobs.

The worker never touches Blender data (bl_pkg's rule): it gets plain arrays, runs the
runtime, and leaves its result or error on the job. The modal operator (main thread)
polls the job from a timer, shows its progress, and applies the result. Torch releases
the GIL inside its kernels, so the UI stays responsive while a step runs.

Cancelling sets an event that the sampler's ``on_step`` callback reads at the next
denoising step; the runtime then raises ``Cancelled`` and nothing is applied.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

_pipelines: dict[tuple, Any] = {}
_pipelines_lock = threading.Lock()
_current: "Job | None" = None
# What the panel says about the last job: ``(level, line)`` pairs, level "INFO", "WARNING" or
# "ERROR" (the LLM fell back, nothing in the database is close, why it failed). Held here,
# not in the scene, so a failed job changes no Blender data and nothing lands in a .blend.
last_notices: list[tuple[str, str]] = []


def pipeline_for(checkpoint, database, decomposer=None, on_loading: Callable[[], None] | None = None):
    """The cached ``AMDPipeline`` for these paths; loads it (slow, first time) otherwise."""
    from ..runtime.pipeline import AMDPipeline
    key = (str(checkpoint), str(database), getattr(decomposer, "cache_key", None))
    with _pipelines_lock:
        if key not in _pipelines:
            if on_loading is not None:
                on_loading()
            _pipelines.clear()  # one model in memory at a time
            _pipelines[key] = AMDPipeline.from_paths(checkpoint, database, decomposer)
        return _pipelines[key]


def forget_pipelines() -> None:
    with _pipelines_lock:
        _pipelines.clear()


@dataclass
class Job:
    """``work(job)`` runs in the worker; it calls ``job.step`` as the sampler progresses."""
    label: str
    work: Callable[["Job"], Any]
    message: str = "Starting…"
    fraction: float = 0.0
    result: Any = None
    error: BaseException | None = None
    started: float = field(default_factory=time.monotonic)
    notices: list = field(default_factory=list)    # (level, line) for the panel, see notify
    _cancel: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> "Job":
        global _current
        if _current is not None and not _current.done:
            raise RuntimeError(f"{_current.label} is still running; cancel it first")
        _current = self
        self._thread = threading.Thread(target=self._run, name=f"AMD {self.label}", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self.result = self.work(self)
        except BaseException as error:  # reported on the main thread, never raised there
            self.error = error

    def say(self, message: str) -> None:
        """What the panel and the status bar show now."""
        self.message = message

    def notify(self, line: str, level: str = "WARNING") -> None:
        """Something the user must know about the result (the panel shows it after the
        job; the console gets it at once, for scripts and logs)."""
        self.notices.append((level, line))
        print(f"AMD for Blender: {line}")

    def step(self, step: int, total: int, _x0=None) -> bool:
        """The sampler's ``on_step``: records progress; False asks it to stop."""
        self.fraction = step / max(total, 1)
        self.say(f"{self.label}: step {step} of {total}")
        return not self._cancel.is_set()

    def cancel(self) -> None:
        self._cancel.set()
        self.say(f"{self.label}: cancelling…")

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    @property
    def done(self) -> bool:
        return self._thread is not None and not self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> "Job":
        if self._thread is not None:
            self._thread.join(timeout)
        return self


def current() -> Job | None:
    """The running job, if any (the panel shows its progress and a Cancel button)."""
    return _current if _current is not None and not _current.done else None


def cancel_current() -> bool:
    job = current()
    if job is None:
        return False
    job.cancel()
    return True
