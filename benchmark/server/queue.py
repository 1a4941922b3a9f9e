"""The scoring queue: jobs in the database, claimed under a lease.

A worker claims the oldest job that is queued, or running with a lease that
ran out (its worker died): ``SELECT ... FOR UPDATE SKIP LOCKED`` on
PostgreSQL, so concurrent workers never wait on or take the same row; an
immediate transaction on SQLite, which holds the write lock for the claim.
Each claim counts an attempt; a job past its attempts is dead-lettered and
its submission refunded. A worker renews its lease with heartbeats and
writes its result only while it still holds the lease, so a job is scored
once even when a worker that was presumed dead comes back.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timedelta

from benchmark.server.models import Job, Score, Submission, utcnow


@dataclass(frozen=True)
class Claim:
    job_id: int
    submission_id: int
    attempt: int


def enqueue(session, submission: Submission, max_attempts: int) -> Job:
    job = Job(submission_id=submission.id, max_attempts=max_attempts)
    submission.state = "queued"
    submission.updated_at = utcnow()
    session.add(job)
    session.flush()
    return job


def _claimable():
    from sqlalchemy import and_, or_

    now = utcnow()
    return or_(Job.state == "queued",
               and_(Job.state == "running", Job.lease_expires_at < now))


def claim(db, worker_id: str, lease_s: float) -> Claim | None:
    """Claim the next job for ``worker_id`` (``None`` when the queue is empty)."""
    from sqlalchemy import select

    while True:
        with db.write() as s:
            job = s.scalar(select(Job).where(_claimable()).order_by(Job.id).limit(1)
                           .with_for_update(skip_locked=True))
            if job is None:
                return None
            now = utcnow()
            sub = s.get(Submission, job.submission_id)
            if job.attempts >= job.max_attempts:
                reason = (f"scoring did not finish in {job.attempts} attempts "
                          f"(last: {job.last_error or 'the worker stopped responding'})")
                _dead(job, sub, reason, now)
                continue
            job.state, job.worker_id = "running", worker_id
            job.attempts += 1
            job.heartbeat_at, job.lease_expires_at = now, now + timedelta(seconds=lease_s)
            job.updated_at = now
            sub.state, sub.updated_at = "scoring", now
            return Claim(job.id, job.submission_id, job.attempts)


def heartbeat(db, claim: Claim, worker_id: str, lease_s: float) -> bool:
    """Renew the lease; ``False`` if the job is no longer this worker's."""
    from sqlalchemy import update

    now = utcnow()
    with db.write() as s:
        res = s.execute(update(Job).where(Job.id == claim.job_id, Job.worker_id == worker_id,
                                          Job.state == "running", Job.attempts == claim.attempt)
                        .values(heartbeat_at=now, lease_expires_at=now + timedelta(
                            seconds=lease_s)))
        return res.rowcount == 1


def _owned(s, claim: Claim, worker_id: str) -> Job | None:
    from sqlalchemy import select

    return s.scalar(select(Job).where(Job.id == claim.job_id, Job.worker_id == worker_id,
                                      Job.state == "running", Job.attempts == claim.attempt)
                    .with_for_update())


def complete(db, claim: Claim, worker_id: str, values: dict, scorer_version: str,
             gt_sha256: str, settings: dict, seconds: float) -> int | None:
    """Record the score (the submission's next version); ``None`` if the lease was lost."""
    from sqlalchemy import func, select

    with db.write() as s:
        job = _owned(s, claim, worker_id)
        if job is None:
            return None
        version = (s.scalar(select(func.max(Score.version))
                            .where(Score.submission_id == job.submission_id)) or 0) + 1
        s.add(Score(submission_id=job.submission_id, version=version, job_id=job.id,
                    values=values, scorer_version=scorer_version, gt_sha256=gt_sha256,
                    settings=settings, seconds=seconds))
        now = utcnow()
        job.state, job.updated_at, job.lease_expires_at = "done", now, None
        sub = s.get(Submission, job.submission_id)
        sub.state, sub.reason, sub.updated_at = "scored", "", now
        return version


def reject(db, claim: Claim, worker_id: str, reason: str) -> bool:
    """The submission itself cannot be scored: ``failed`` (counts against quota)."""
    with db.write() as s:
        job = _owned(s, claim, worker_id)
        if job is None:
            return False
        now = utcnow()
        job.state, job.last_error, job.updated_at = "failed", reason, now
        sub = s.get(Submission, job.submission_id)
        sub.state, sub.reason, sub.updated_at = "failed", reason, now
        return True


def retry_or_dead(db, claim: Claim, worker_id: str, reason: str) -> str | None:
    """A server-side failure: back to the queue, or dead (refunded) after the last
    attempt. Returns the job's new state (``None`` if the lease was lost)."""
    with db.write() as s:
        job = _owned(s, claim, worker_id)
        if job is None:
            return None
        now = utcnow()
        job.last_error = reason
        sub = s.get(Submission, job.submission_id)
        if job.attempts >= job.max_attempts:
            _dead(job, sub, f"scoring failed in {job.attempts} attempts (last: {reason})", now)
            return "dead"
        job.state, job.worker_id, job.lease_expires_at, job.updated_at = \
            "queued", None, None, now
        sub.state, sub.updated_at = "queued", now
        return "queued"


def _dead(job: Job, sub: Submission, reason: str, now) -> None:
    job.state, job.last_error, job.updated_at, job.lease_expires_at = "dead", reason, now, None
    sub.state, sub.reason, sub.refunded, sub.updated_at = "dead", reason, True, now


def position(session, submission_id: int) -> int | None:
    """1-based place of the submission's queued job (``None`` if not queued)."""
    from sqlalchemy import func, select

    job = session.scalar(select(Job).where(Job.submission_id == submission_id,
                                           Job.state == "queued").order_by(Job.id.desc()))
    if job is None:
        return None
    return session.scalar(select(func.count()).select_from(Job).where(
        Job.state == "queued", Job.id < job.id)) + 1
