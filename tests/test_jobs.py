"""The worker-thread jobs behind Generate: progress, cancel, one at a time, loading notice."""
import threading
import time

import pytest


def test_progress_and_cancel(addon):
    started = threading.Event()

    def work(job):
        for step in range(1, 10_000):
            started.set()
            if not job.step(step, 10_000):
                raise RuntimeError("stopped")
            time.sleep(0.001)
        return "finished"
    job = addon.jobs.Job("Generate", work).start()
    assert started.wait(10)
    assert addon.jobs.current() is job
    with pytest.raises(RuntimeError, match="still running"):
        addon.jobs.Job("Other", lambda job: None).start()
    assert addon.jobs.cancel_current()
    job.wait(10)
    assert job.done and job.cancelled and job.result is None
    assert "cancelling" in job.history[-1] or "step" in job.history[-1]
    assert 0 < job.fraction < 1
    assert addon.jobs.current() is None and not addon.jobs.cancel_current()


def test_errors_stay_on_the_job(addon):
    def work(job):
        raise ValueError("bad prompt")
    job = addon.jobs.Job("Generate", work).start().wait(10)
    assert isinstance(job.error, ValueError) and job.result is None


def test_first_generation_says_it_is_loading(addon):
    import bpy
    addon.jobs.forget_pipelines()
    checkpoint = addon.preferences.checkpoint_path(bpy.context)
    database = addon.preferences.database_path(bpy.context)

    def work(job):
        return addon.operators._loader(job, checkpoint, database, None)()
    first = addon.jobs.Job("Generate", work).start().wait(120)
    assert first.error is None and first.history[0].startswith("Loading the AMD model")
    assert addon.jobs.is_loaded(checkpoint, database)
    second = addon.jobs.Job("Generate", work).start().wait(120)
    assert second.result is first.result and second.history == []   # cached: no notice


def test_generate_is_refused_while_a_job_runs(addon):
    import bpy
    release = threading.Event()
    job = addon.jobs.Job("Generate", lambda job: release.wait(10)).start()
    try:
        assert not bpy.ops.amd.generate.poll()
        assert bpy.ops.amd.cancel.poll()
    finally:
        release.set()
        job.wait(10)
    assert not bpy.ops.amd.cancel.poll()
