"""The FORCE paper's Figure 5: the body leans against the load further as the
resistance grows.

The lean of one sequence or trial is the mean horizontal shift of the body's centre of
mass from the ankle midpoint over its interaction frames
(:func:`benchmark.metrics.com_shift`, positive towards the object), signed by the load
the body resists (``LOAD_SIGN``): into a push, away from a pull or a carried weight.
The response is the Pearson r of the lean against the resistance on the same object:
resistance and lean are centred per action and object first (an object's own shape
and an action's own posture are not a response to the resistance, and in the release
they change with it: the light backpack, the heavy laundry basket), then r is taken per
action and pooled over the actions. It counts the interactions in which the object
moved: an attempt that failed (the release's outcome
``failed``; online, an object that never moved) did not overcome the resistance, so
its lean says nothing about the lean that does.

In the release one object's resistance varies with the mass added to it. The online
trials set pushes and pulls at the objects' own masses only, so across them the
resistance and the object change together; :func:`sweep_trials` repeats each online
trial with ``SWEEP_KG`` added to its object, everything else the same, so that a
method's response to the resistance alone is measured.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

LOAD_SIGN = {"push": 1.0, "pull": -1.0, "carry": -1.0}
"""Per action, the sign that turns the CoM shift towards the object into the lean
against the load: a push is resisted leaning into it, a pull leaning back from it, a
carried weight leaning away from it"""

ACTIONS = ("push", "pull", "carry")

SWEEP_KG = (0.0, 10.0, 20.0)
"""Added masses of the resistance sweep (kg): the release's steps; at 20 kg the
heaviest push / pull object (the chair, 26 kg) stays under the data's push / pull
capacity (299 N)"""


class Series(NamedTuple):
    """Figure 5's points, one per sequence or trial: five (N,) arrays."""

    resistance: np.ndarray
    """newtons (a sequence's largest)"""
    lean: np.ndarray
    """metres, against the load (:func:`lean`); NaN without an interaction frame"""
    action: np.ndarray
    """str: push | pull | carry"""
    object: np.ndarray
    """str: the object's name"""
    moved: np.ndarray
    """bool: the object moved (the attempt did not fail)"""


def lean(shift: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The lean against the load (m) from the shift towards the object.

    shift : (N,) float, metres (NaN where a sequence had no interaction frame);
    actions : (N,) str, push | pull | carry.
    """
    sign = np.array([LOAD_SIGN[str(a)] for a in actions], dtype=np.float64)
    return sign * np.asarray(shift, dtype=np.float64)


def response(series: Series, moved_only: bool = True) -> dict:
    """Pearson r of the lean against the resistance on the same object, per action and
    pooled over the actions (resistance and lean centred per action and object).

    Returns ``{"push": {"n", "r"}, "pull": ..., "carry": ..., "all": {"n", "r"}}``; r is
    None with fewer than 3 pairs or no spread of resistance; an action with no pair is
    left out. ``moved_only``: count only the interactions whose object moved.
    """
    from baselines.plots import pearson

    res = np.asarray(series.resistance, dtype=np.float64)
    y = np.asarray(series.lean, dtype=np.float64)
    acts, objs = np.asarray(series.action).astype(str), np.asarray(series.object).astype(str)
    ok = np.isfinite(res) & np.isfinite(y)
    if moved_only:
        ok &= np.asarray(series.moved, dtype=bool)
    rc, yc = res.copy(), y.copy()
    for key in {(a, o) for a, o in zip(acts[ok], objs[ok], strict=True)}:
        m = ok & (acts == key[0]) & (objs == key[1])
        rc[m] -= res[m].mean()
        yc[m] -= y[m].mean()
    out: dict[str, dict] = {}
    for a in ACTIONS:
        m = ok & (acts == a)
        if m.any():
            out[a] = {"n": int(m.sum()), "r": pearson(rc[m], yc[m])}
    out["all"] = {"n": int(ok.sum()), "r": pearson(rc[ok], yc[ok]) if ok.any() else None}
    return out


def sweep_trials(trials, capacity_N: dict[str, float], masses=SWEEP_KG) -> list:
    """Each online trial again with each of ``masses`` (kg) added to its object's own
    mass, the rest unchanged; ids ``<trial>@<mass>kg``. Only the feasible ones (the
    resistance within the action class's ``capacity_N``) are kept: the sweep asks how
    a method leans to move an object, not whether it gives up.

    trials : :class:`benchmark.protocols.Trial` list; capacity_N : {"carry",
    "push_pull"} -> N.
    """
    from benchmark.protocols import G

    out = []
    for tr in trials:
        own_kg = tr.resistance_N / G - tr.added_mass_kg
        cls = "carry" if tr.action == "carry" else "push_pull"
        for m in masses:
            res = (own_kg + m) * G
            if res > capacity_N.get(cls, np.inf):
                continue
            out.append(replace(tr, trial_id=f"{tr.trial_id}@{m:g}kg", added_mass_kg=float(m),
                               resistance_N=float(res), feasible=True))
    return out


def sequence_moved(seq) -> bool:
    """Whether a release sequence's object moved: its outcome is not ``failed`` (a
    sequence without an outcome counts as moved)."""
    return "outcome" not in seq.data or str(seq["outcome"]) != "failed"


def before_contact(active: np.ndarray, frames: int) -> np.ndarray:
    """active : (T,) bool interaction frames  ->  (T,) bool: the ``frames`` frames before
    the first one (fewer where it comes sooner; none without an interaction frame)."""
    active = np.asarray(active, dtype=bool)
    out = np.zeros_like(active)
    if active.any():
        t0 = int(np.flatnonzero(active)[0])
        out[max(0, t0 - int(frames)):t0] = True
    return out


def data_series(dataset, before_s: float = 0.0) -> Series:
    """Every sequence of ``dataset`` (its own motion); moved: an outcome other than
    ``failed``. ``before_s`` > 0: the lean over that many seconds before the hands first
    touch the object instead of over the interaction (the approach: in the release the
    lean against a heavy load starts there)."""
    from benchmark import metrics

    res, shift, acts, objs, moved = [], [], [], [], []
    for n in sorted(p.stem for p in (Path(dataset.root) / "sequences").glob("*.npz")):
        seq = dataset.sequence(n)
        frames = seq.active if before_s <= 0 else before_contact(
            seq.active, round(before_s * float(seq.fps)))
        c = metrics.com_shift(seq["joints"], seq["obj_trans"], frames)
        res.append(float(np.max(seq["resistance"])))
        shift.append(np.nan if c is None else c)
        acts.append(seq.action)
        objs.append(str(seq["obj_id"]))
        moved.append(sequence_moved(seq))
    acts = np.array(acts)
    return Series(np.array(res), lean(np.array(shift), acts), acts, np.array(objs),
                  np.array(moved, dtype=bool))


def offline_series(offline_sub: Path, data: Path) -> Series:
    """A test-split submission's points, one per sequence, from its scoring rows
    (moved: the sequence's outcome is not ``failed``)."""
    from benchmark.scoring import score_table

    _, table = score_table(offline_sub, data)
    acts = np.array([r["action"] for r in table.rows])
    moved = np.array([str(r.get("outcome", "success")) != "failed" for r in table.rows],
                     dtype=bool)
    return Series(table.col("resistance_N"), lean(table.col("com_shift_m"), acts), acts,
                  np.array([str(r["object"]) for r in table.rows]), moved)


def online_series(dataset, online_sub: Path, trials, contact_m: float = 0.10) -> Series:
    """An online submission's points, one per trial of ``trials``; the interaction
    frames are those where every required wrist is within ``contact_m`` of the object's
    surface, moved is an outcome in which the object moved
    (:func:`baselines.report.trial_outcome`)."""
    from baselines.report import OUTCOMES, REQUIRED_HANDS, trial_motions, trial_outcome
    from benchmark import metrics

    res, shift, acts, objs, moved = [], [], [], [], []
    for tr, j, ot, wd in trial_motions(dataset, online_sub, trials):
        active = (wd[:, REQUIRED_HANDS[tr.hands]] < contact_m).all(axis=1)
        c = metrics.com_shift(j, ot, active)
        res.append(tr.resistance_N)
        shift.append(np.nan if c is None else c)
        acts.append(tr.action)
        objs.append(tr.object)
        moved.append(trial_outcome(tr, wd, ot) in (OUTCOMES[0], OUTCOMES[3]))
    acts = np.array(acts)
    return Series(np.array(res), lean(np.array(shift), acts), acts, np.array(objs),
                  np.array(moved, dtype=bool))


def finding(label: str, resp: dict) -> str:
    """One line of RESULTS.md's findings for a :func:`response`."""
    def r_(v):
        return "–" if v["r"] is None else f"{v['r']:.2f}"

    per = ", ".join(f"{a} {r_(resp[a])} (n={resp[a]['n']})" for a in ACTIONS if a in resp)
    return (f"CoM lean against the load vs resistance on the same object (Figure 5), {label}, "
            f"objects that moved: Pearson r = {r_(resp['all'])} (n={resp['all']['n']}; the "
            f"paper's Figure 5 rises); per action: {per}")


PROBE_SCALES = (0.5, 1.0, 2.0)
"""The resistance scales of :func:`resistance_probe`"""


def resistance_probe(bundle, dataset, splits=("val", "test"), scales=PROBE_SCALES,
                     actions=("push", "pull"), seed: int = 0) -> dict:
    """How far a method's own lean follows its resistance input alone, offline: the
    interactions of ``actions`` (pushes and pulls) in ``splits`` whose object moved are
    rolled out again with the resistance signal scaled by each of ``scales`` and the
    human force alike (so the
    force, which FORCE sees in units of the resistance, is the same input), everything
    else the data's. Returns ``{"n": {action: count}, "data": {action: mean lean (m)},
    scale: {action: mean lean (m)}}`` (the lean over the data's interaction frames).

    bundle : a trained :class:`baselines.common.checkpoint.Bundle`; dataset : a
    :class:`benchmark.data.Dataset` with those splits."""
    from dataclasses import replace as dc_replace

    from baselines.common.rollout import Rollout
    from benchmark import metrics
    from benchmark.controller import offline_episode

    seqs = [s for sp in splits for s in dataset.sequences(sp)
            if s.action in actions and sequence_moved(s)]
    acts = np.array([s.action for s in seqs])

    def mean_lean(joints_of) -> dict[str, float]:
        le = np.array([LOAD_SIGN[s.action] * (metrics.com_shift(joints_of(i), s["obj_trans"],
                                                                 s.active) or np.nan)
                       for i, s in enumerate(seqs)])
        return {a: float(np.nanmean(le[acts == a])) for a in actions if (acts == a).any()}

    out = {"n": {a: int((acts == a).sum()) for a in actions},
           "data": mean_lean(lambda i: seqs[i]["joints"])}
    for k in scales:
        eps = []
        for s in seqs:
            e = offline_episode(s)
            c = dict(e.control)
            c["resistance"] = np.asarray(c["resistance"], np.float64) * k
            c["human_force"] = np.asarray(c["human_force"], np.float64) * k
            eps.append(dc_replace(e, control=c))
        res = Rollout(bundle, dataset, seed=seed).run(eps) if eps else []
        out[float(k)] = mean_lean(lambda i, res=res: res[i]["joints"])
    return out
