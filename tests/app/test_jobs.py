"""Background jobs: progress, results, user errors, bugs and cancel, and lazy stage lookup."""

from __future__ import annotations

import threading

from app.jobs import Job, JobStatus, pipeline_function, stage_function
from pipeline.errors import R2R2RError
from pipeline.progress import report


def _run(work, **kw) -> tuple[Job, list[JobStatus]]:
    seen: list[JobStatus] = []
    job = Job("t", listener=lambda s: seen.append(JobStatus(**vars(s))), min_interval_s=0.0, **kw)
    assert job.start(work)
    job.join(10)
    return job, seen


def test_progress_and_result() -> None:
    def work(progress, cancel: threading.Event) -> int:
        for i in range(1, 4):
            report(progress, "t", i, 3, f"step {i}")
        return 42

    job, seen = _run(work)
    assert job.status.state == "done" and job.status.result == 42 and job.status.fraction == 1.0
    assert [s.done for s in seen if s.state == "running"][-3:] == [1, 2, 3]
    assert seen[-1].state == "done"


def test_user_error_and_bug_are_reported_not_raised() -> None:
    def user_error(progress, cancel):
        raise R2R2RError("needs reconstruct first")

    def bug(progress, cancel):
        raise ZeroDivisionError("oops")

    job, _ = _run(user_error)
    assert (job.status.state, job.status.message) == ("failed", "needs reconstruct first")
    job, _ = _run(bug)
    assert job.status.state == "failed" and "ZeroDivisionError" in job.status.message


def test_cancel_and_single_run() -> None:
    started = threading.Event()

    def work(progress, cancel: threading.Event) -> None:
        started.set()
        cancel.wait(10)

    job = Job("t")
    assert job.start(work)
    started.wait(5)
    assert not job.start(work)  # one at a time
    job.request_cancel()
    job.join(5)
    assert job.status.state == "cancelled"


def test_rate_and_eta() -> None:
    s = JobStatus(state="running", done=10, total=40, elapsed_s=60.0)
    assert s.rate_per_min == 10.0
    assert s.eta_s == 180.0
    assert JobStatus().eta_s is None


def test_missing_stage_is_not_available() -> None:
    assert stage_function("nonexistent_stage").fn is None
    assert "not available yet" in stage_function("nonexistent_stage").reason
    assert stage_function("track").fn is not None  # landed
    assert pipeline_function("task", "no_such_function").fn is None


def test_every_pipeline_function_the_app_names_exists() -> None:
    """A name the app looks up lazily and gets wrong would silently fall back or disable a button."""
    import re
    from pathlib import Path

    source = "\n".join(
        p.read_text() for p in Path(__file__).parents[2].joinpath("app").rglob("*.py")
    )
    named = set(re.findall(r'pipeline_function\("([\w.]+)", "(\w+)"\)', source))
    stages = set(re.findall(r'stage_function\("(\w+)"\)', source))
    assert len(named) >= 6 and stages == {"reconstruct", "track", "plan", "generate"}
    for module, name in sorted(named):
        assert pipeline_function(module, name).fn is not None, (module, name)
    for stage in sorted(stages):
        assert stage_function(stage).fn is not None, stage
