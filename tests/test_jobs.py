"""The worker-thread jobs behind Generate: progress, cancel, one at a time, loading notice."""
import threading
import time

import pytest


def test_progress_and_cancel(addon):
    """Cancel shows "cancelling…" at once, and the sampler's next step is told to stop."""
    stepped, go, answers = threading.Event(), threading.Event(), []

    def work(job):
        answers.append(job.step(1, 10))
        stepped.set()
        go.wait(10)                  # the test cancels here: no step can overwrite its message
        answers.append(job.step(2, 10))
        if not answers[-1]:
            raise RuntimeError("stopped")
        return "finished"
    job = addon.jobs.Job("Generate", work).start()
    assert stepped.wait(10)
    assert addon.jobs.current() is job and job.message == "Generate: step 1 of 10"
    with pytest.raises(RuntimeError, match="still running"):
        addon.jobs.Job("Other", lambda job: None).start()
    assert addon.jobs.cancel_current()
    assert job.message == "Generate: cancelling…" and job.cancelled
    go.set()
    job.wait(10)
    assert answers == [True, False]          # the step after the cancel returned False
    assert job.done and job.result is None and str(job.error) == "stopped"
    assert job.fraction == pytest.approx(0.2)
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
    assert first.error is None and first.message.startswith("Loading the AMD model")
    second = addon.jobs.Job("Generate", work).start().wait(120)
    assert second.result is first.result and second.message == "Starting…"  # cached: no notice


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
