"""Administration: users and tokens, phases, downloadable splits, baseline entries and
re-scoring. Run through ``forcekit admin ...`` against the server's database."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from benchmark.server import auth, queue
from benchmark.server.db import Database
from benchmark.server.downloads import split_files, verify
from benchmark.server.models import (
    DownloadSplit,
    Phase,
    Score,
    Submission,
    User,
    utcnow,
)
from benchmark.server.settings import ServerSettings
from core.errors import ConfigError, SchemaError

BASELINE_TEAM = "forcekit-baselines"


def create_user(db: Database, name: str, team: str, admin: bool = False,
                scopes=auth.DEFAULT_SCOPES, expires_days: float | None = 90) -> str:
    with db.write() as s:
        return auth.create_user(s, name, team, admin, scopes, expires_days)[1]


def create_token(db: Database, name: str, scopes=auth.DEFAULT_SCOPES,
                 expires_days: float | None = 90) -> str:
    from sqlalchemy import select

    with db.write() as s:
        user = s.scalar(select(User).where(User.name == name))
        if user is None:
            raise ConfigError(f"no user {name!r} (admin create-user first)")
        return auth.issue_token(s, user, scopes, expires_days)


def create_phase(db: Database, settings: ServerSettings, name: str, split: str, hidden: bool,
                 daily: int, total: int, description: str = "") -> Phase:
    """Create or update a phase; its split must exist in the served dataset."""
    from sqlalchemy import select

    from benchmark.data import Dataset

    Dataset(settings.data).split(split)  # raises naming the splits there are
    if daily < 1 or total < daily:
        raise ConfigError(f"quotas daily={daily}, total={total}: need 1 <= daily <= total")
    with db.write() as s:
        if hidden and s.scalar(select(DownloadSplit).where(DownloadSplit.name == split)):
            raise ConfigError(f"split {split!r} is offered for download; a hidden phase "
                              "cannot score against it")
        phase = s.scalar(select(Phase).where(Phase.name == name))
        if phase is None:
            phase = Phase(name=name, split=split)
            s.add(phase)
        phase.split, phase.hidden = split, hidden
        phase.daily_quota, phase.total_quota = daily, total
        phase.description = description
        s.flush()
        return phase


def add_split(db: Database, settings: ServerSettings, name: str, license_text: str) -> int:
    """Offer split ``name`` for download under ``license_text``; checks every file
    against the manifest. A split a hidden phase scores against is refused; its inputs
    package ``<split>-inputs`` (:mod:`benchmark.inputs`: control signals, no body
    motion) is written from the split and offered."""
    from sqlalchemy import select

    from benchmark.inputs import SUFFIX, package_files, write_inputs

    if not license_text.strip():
        raise ConfigError("a downloadable split needs a license text (--license FILE)")
    if name.endswith(SUFFIX):  # a split's inputs package: (re)written from the split
        write_inputs(settings.data, name[:-len(SUFFIX)])
        files = package_files(settings.data, name)
    else:
        files = split_files(settings.data, name)
    verify(settings.data, files)
    digest = hashlib.sha256(license_text.encode()).hexdigest()
    with db.write() as s:
        if s.scalar(select(Phase).where(Phase.split == name, Phase.hidden.is_(True))):
            raise ConfigError(f"split {name!r} is the hidden ground truth of a phase and is "
                              "never served")
        row = s.scalar(select(DownloadSplit).where(DownloadSplit.name == name))
        if row is None:
            row = DownloadSplit(name=name, license_text=license_text, license_sha256=digest)
            s.add(row)
        row.license_text, row.license_sha256 = license_text, digest
    return len(files)


def _baseline_account(s) -> tuple:
    """The team and user that own the imported and computed entries (made once)."""
    from sqlalchemy import select

    team = auth.team_named(s, BASELINE_TEAM)
    user = s.scalar(select(User).where(User.name == BASELINE_TEAM))
    if user is None:
        user = User(name=BASELINE_TEAM, team_id=team.id)
        s.add(user)
        s.flush()
    return team, user


def seed_baselines(db: Database, settings: ServerSettings, results: Path, phase: str
                   ) -> dict:
    """Leaderboard entries for the shipped methods from a ``forcekit baselines`` results
    file (method -> protocol -> figures). Each is marked as a baseline and imported, with
    the file and the training data's hash as its source, but only when it was computed
    on the served dataset: its ``training.data_hash`` must be the served train split's
    (:func:`benchmark.data.split_hash`) and, where the file records them, its
    ``scored_on`` hashes the phase's ground truth (:func:`benchmark.scoring.targets_sha256`).
    Returns ``{"added": n, "refused": {method: reason}}``."""
    from sqlalchemy import select

    from benchmark.data import Dataset, legacy_split_hash, split_hash
    from benchmark.scoring import targets_sha256
    from benchmark.server.score_job import numbers_only
    from benchmark.server.worker import scorer_version

    results = Path(results)
    try:
        doc = json.loads(results.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{results}: not a readable results file ({exc})") from exc
    if isinstance(doc, dict) and isinstance(doc.get("methods"), dict):
        doc = doc["methods"]  # forcekit baselines' results: settings and findings beside
    added, refused = 0, {}
    dataset = Dataset(settings.data)
    served = split_hash(dataset, "train")
    accepted = {served, legacy_split_hash(dataset, "train")}  # older files
    gts: dict[str, str] = {}  # protocol -> the phase's ground-truth hash (read once)
    with db.write() as s:
        p = s.scalar(select(Phase).where(Phase.name == phase))
        if p is None:
            raise ConfigError(f"no phase {phase!r} (admin create-phase first)")
        team, user = _baseline_account(s)
        for method, entry in sorted(doc.items()):
            if not isinstance(entry, dict):
                raise SchemaError(results, method, "an object of protocol -> figures",
                                  type(entry).__name__)
            trained = str((entry.get("training") or {}).get("data_hash", ""))
            if trained not in accepted:
                refused[method] = (f"trained on data {trained[:12] or '(not recorded)'}, not "
                                   f"the served train split ({served[:12]})")
                continue
            for protocol in ("offline", "online"):
                if not isinstance(entry.get(protocol), dict):
                    continue
                on = (entry.get("scored_on") or {}).get(protocol)
                gt = gts.get(protocol) or gts.setdefault(
                    protocol, targets_sha256(settings.data, protocol, p.split))
                if on is not None and on != gt and on != (
                        gts.get(f"{protocol}:bytes") or gts.setdefault(  # results of before
                            f"{protocol}:bytes", targets_sha256(settings.data, protocol,
                                                                p.split, content=False))):
                    refused[f"{method} {protocol}"] = (
                        f"scored against ground truth {str(on)[:12]}, not phase {phase!r}'s "
                        f"({gt[:12]})")
                    continue
                values = numbers_only(entry[protocol])
                digest = hashlib.sha256(json.dumps([method, protocol, values],
                                                   sort_keys=True).encode()).hexdigest()
                if s.scalar(select(Submission).where(Submission.team_id == team.id,
                                                     Submission.phase_id == p.id,
                                                     Submission.sha256 == digest)):
                    continue
                about = entry.get("about") if isinstance(entry.get("about"), dict) else {}
                url = str(about.get("url", ""))  # declared once, in baselines.methods
                if url and not url.startswith(("https://", "http://")):
                    raise SchemaError(results, f"{method}.about.url", "an http(s) link", url)
                sub = Submission(team_id=team.id, user_id=user.id, phase_id=p.id,
                                 sha256=digest, method=method, protocol=protocol,
                                 paper_url=url, baseline=True, state="scored")
                s.add(sub)
                s.flush()
                data_hash = trained[:12]
                s.add(Score(submission_id=sub.id, version=1, values=values,
                            scorer_version=f"{scorer_version()} (imported)", gt_sha256=gt,
                            settings={"protocol": protocol, "split": p.split},
                            source=f"{results.name}; trained on data {data_hash}"))
                added += 1
    return {"added": added, "refused": refused}


LICENSE_TEMPLATE = Path(__file__).with_name("data") / "license_template.txt"
ADMIN_TOKEN_FILE = "admin.token"


BOUNDS = {"gt-replay": "upper", "constant-velocity": "lower"}
"""The reference methods the leaderboard shows as its bounds: the ground truth replayed
(the data's own figures) and constant velocity (the naive floor)."""


def seed_references(db: Database, settings: ServerSettings, phase: str) -> int:
    """Leaderboard entries for the two reference methods, computed here on the served
    data (both protocols, the phase's split) and marked as bounds (``kind: bound``);
    their submissions are kept under ``<state>/references/<phase>/``. Safe to repeat:
    returns entries added."""
    from sqlalchemy import select

    from benchmark.data import Dataset
    from benchmark.references import PROTOCOLS, reference_controller, write_reference
    from benchmark.scoring import score, targets_sha256
    from benchmark.server.score_job import numbers_only
    from benchmark.server.worker import scorer_version

    ds = Dataset(settings.data)
    with db.read() as s:
        p = s.scalar(select(Phase).where(Phase.name == phase))
        if p is None:
            raise ConfigError(f"no phase {phase!r} (admin create-phase first)")
        split = p.split
    out = Path(settings.state) / "references" / phase
    added = 0
    for method, bound in BOUNDS.items():
        name = reference_controller(method, ds).name
        for protocol in PROTOCOLS:
            path, _ = write_reference(method, ds, protocol,
                                      out / f"{method}_{protocol}.npz", split)
            values = numbers_only(score(path, settings.data, split))
            digest = hashlib.sha256(json.dumps([name, protocol, bound, values],
                                               sort_keys=True).encode()).hexdigest()
            with db.write() as s:
                team, user = _baseline_account(s)
                if s.scalar(select(Submission).where(Submission.team_id == team.id,
                                                     Submission.phase_id == p.id,
                                                     Submission.sha256 == digest)):
                    continue
                sub = Submission(team_id=team.id, user_id=user.id, phase_id=p.id,
                                 sha256=digest, method=name, protocol=protocol,
                                 baseline=True, state="scored")
                s.add(sub)
                s.flush()
                s.add(Score(submission_id=sub.id, version=1, values=values,
                            scorer_version=scorer_version(),
                            gt_sha256=targets_sha256(settings.data, protocol, split),
                            settings={"protocol": protocol, "split": split, "bound": bound},
                            source=f"reference method, the {bound} bound: computed by the "
                                   "server on the served data"))
                added += 1
    return added


def init(db: Database, settings: ServerSettings, license_text: str | None = None,
         results: Path | None = None, test_quota: tuple[int, int] = (5, 100),
         val_quota: tuple[int, int] = (20, 1000), references: bool = False) -> dict:
    """Set up a fresh server in one go (safe to repeat): phase ``test`` (hidden, on the
    test split) and ``val`` (public, on the val split), the train and val splits offered
    for download under ``license_text`` (default: the shipped template), baseline
    entries from ``results`` (those computed on the served data), with ``references``
    the two reference methods as bounds of each phase (:func:`seed_references`), and a
    host administrator whose token is written to ``<state>/admin.token`` (mode 600) the
    first time."""
    from sqlalchemy import select

    from benchmark.data import Dataset
    from core.atomic_io import atomic_path

    ds = Dataset(settings.data)
    create_phase(db, settings, "test", "test", True, *test_quota,
                 "hidden test split: scores only, the ground truth never leaves the server")
    offered = ["train"]
    if ds.split("val"):
        create_phase(db, settings, "val", "val", False, *val_quota,
                     "validation split: its ground truth is public")
        offered.append("val")
    text = license_text or LICENSE_TEMPLATE.read_text()
    offered.append("test-inputs")  # what a method needs for a test submission
    for split in offered:
        add_split(db, settings, split, text)
    seeded = seed_baselines(db, settings, results, "test") if results else \
        {"added": 0, "refused": {}}
    bounds = sum(seed_references(db, settings, ph) for ph in
                 ["test"] + (["val"] if "val" in offered else [])) if references else 0
    token_file = Path(settings.state) / ADMIN_TOKEN_FILE
    with db.read() as s:
        has_admin = s.scalar(select(User).where(User.is_admin.is_(True))) is not None
    if not has_admin:
        token = create_user(db, "host", "hosts", admin=True, expires_days=None)
        with atomic_path(token_file) as tmp:  # readable by the host only, from the start
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as fh:
                fh.write(token + "\n")
    return {"phases": ["test"] + (["val"] if "val" in offered else []),
            "downloads": offered, "baselines": seeded, "bounds": bounds,
            "admin_token": str(token_file) if token_file.exists() else None,
            "license_template": license_text is None}


def rescore(db: Database, settings: ServerSettings, submission_ids: list[int] | None = None,
            phase: str | None = None) -> list[int]:
    """Queue scored / failed / dead submissions again; each new score is a new version."""
    from sqlalchemy import select

    with db.write() as s:
        q = select(Submission).where(Submission.stored_name.is_not(None),
                                     Submission.state.in_(("scored", "failed", "dead")))
        if submission_ids:
            q = q.where(Submission.id.in_(submission_ids))
        if phase:
            q = q.join(Phase, Phase.id == Submission.phase_id).where(Phase.name == phase)
        subs = list(s.scalars(q))
        for sub in subs:
            sub.reason, sub.updated_at = "", utcnow()
            queue.enqueue(s, sub, settings.max_attempts)
        return [x.id for x in subs]
