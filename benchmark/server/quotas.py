"""Per-phase quotas per team: a daily (UTC) and a total allowance.

Only stored submissions count: one refused by the checker never is stored,
and one refunded (dead after server-side failures) stops counting.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from benchmark.server.models import Phase, Submission, utcnow


@dataclass(frozen=True)
class Quota:
    daily_quota: int
    daily_used: int
    total_quota: int
    total_used: int
    next_slot_at: datetime | None
    """When the next submission may be made: ``None`` when one may be made now;
    ``datetime.max`` when the total allowance is spent (never)."""

    @property
    def available(self) -> bool:
        return self.next_slot_at is None

    def as_dict(self) -> dict:
        never = self.next_slot_at == datetime.max
        return {"daily_quota": self.daily_quota, "daily_used": self.daily_used,
                "total_quota": self.total_quota, "total_used": self.total_used,
                "remaining_today": max(0, min(self.daily_quota - self.daily_used,
                                              self.total_quota - self.total_used)),
                "available": self.available,
                "next_slot_at": None if self.next_slot_at is None or never
                else self.next_slot_at.isoformat() + "Z",
                "exhausted": never}


def day_start(now: datetime) -> datetime:
    return now.replace(hour=0, minute=0, second=0, microsecond=0)


def quota_of(session, phase: Phase, team_id: int, now: datetime | None = None) -> Quota:
    """The team's use of ``phase``'s quotas at ``now`` (naive UTC)."""
    from sqlalchemy import func, select

    now = now or utcnow()
    counted = (Submission.phase_id == phase.id, Submission.team_id == team_id,
               Submission.refunded.is_(False), Submission.baseline.is_(False))
    total = session.scalar(select(func.count()).select_from(Submission).where(*counted))
    daily = session.scalar(select(func.count()).select_from(Submission).where(
        *counted, Submission.created_at >= day_start(now)))
    nxt = None
    if total >= phase.total_quota:
        nxt = datetime.max
    elif daily >= phase.daily_quota:
        nxt = day_start(now) + timedelta(days=1)
    return Quota(phase.daily_quota, daily, phase.total_quota, total, nxt)
