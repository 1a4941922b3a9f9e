"""The baselines' results: ``results.json`` and ``RESULTS.md`` (every method's offline
and online figures with their 95 % intervals, beside the FORCE paper's), and the paper's
Figure 5 (the centre of mass's lean against resistance: :mod:`baselines.com_response`)."""

from __future__ import annotations

import inspect
import json
import os
from pathlib import Path

import numpy as np

from benchmark import registry
from core.config import to_dict

PAPER = {
    "offline": {"mpjpe_cm": "6.0–8.7", "foot_slide_cm": "4.46 (best)",
                "non_collision_pct": "84"},
    "online": {"success_rate_pct": "66–97.5", "diversity": "0.891 (FORCE); data 0.906"},
}
"""The FORCE paper's figures (3DV 2025, Tables 1 and 2) as far as this project records
them: the range over the four methods (FORCE, NSM, SAMP, InterDiff) where a range is
given, else the figure named. Per-method figures are not transcribed here."""

OFFLINE_KEYS = ("mpjpe_cm", "mpjpe_root_relative_cm", "non_collision_pct", "penetration_cm",
                "foot_slide_cm", "contact_f1_pct")
ONLINE_KEYS = ("diversity", "success_rate_pct", "execution_time_s", "non_collision_pct",
               "foot_slide_cm")


def _keys(protocol: str, wanted: tuple[str, ...]) -> list[str]:
    have = set(registry.keys(protocol))
    return [k for k in wanted if k in have]


def results_doc(scores: dict[str, dict]) -> dict:
    """method -> {about: description, paper, url, family (what the server's seeded
    entries show), offline, online: {key: value, key_ci95: [lo, hi], dataset: the data's
    own figures}, training, scored_on: protocol -> the ground truth's hash}."""
    from baselines.methods import METHODS, about

    out = {}
    for name, s in scores.items():
        entry = {"about": about(name)} if name in METHODS else {}
        for proto in ("offline", "online"):
            sc = s[proto]
            entry[proto] = {}
            for k in registry.keys(proto):
                entry[proto][k] = sc.get(k)
                if f"{k}_ci95" in sc:
                    entry[proto][f"{k}_ci95"] = sc[f"{k}_ci95"]
            entry[proto]["dataset"] = sc.get("dataset")
        tr = s["training"]
        entry["training"] = {k: tr[k] for k in ("seconds", "motion_frames_per_s", "samples",
                                                 "sequences", "final_loss", "data_hash",
                                                 "code_version", "device")}
        entry["training"]["frames"] = tr["curve"]["frames"][-1] if tr["curve"]["frames"] else 0
        entry["training"]["final_val_loss"] = tr["curve"]["val"][-1] if tr["curve"]["val"] \
            else None
        if s.get("scored_on"):  # the ground truth's hashes: the server seeds only on it
            entry["scored_on"] = s["scored_on"]
        entry["rollout_seconds"] = s.get("rollout_seconds")
        if s.get("sweep_seconds"):  # the resistance sweep's rollouts (Figure 5)
            entry["sweep_seconds"] = s["sweep_seconds"]
        entry["scoring_seconds"] = s.get("scoring_seconds")
        out[name] = entry
    return out


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}"


def _cell(entry: dict, key: str) -> str:
    v, ci = entry.get(key), entry.get(f"{key}_ci95")
    if v is None:
        return "–"
    if ci and None not in ci:
        return f"{_fmt(v)} [{_fmt(ci[0])}, {_fmt(ci[1])}]"
    return _fmt(v)


def _reference_row(methods: dict[str, dict], proto: str, keys: list[str]) -> str | None:
    """The data's own figures (the ground truth, by each metric's definition)."""
    any_s = next(iter(methods.values()), None)
    ref = {} if any_s is None else (any_s[proto].get("dataset") or {})
    if not any(ref.get(k) is not None for k in keys):
        return None
    return "| data (ground truth) | " + " | ".join(_fmt(ref.get(k)) for k in keys) + " |"


ANALYSES_MARKER = ("<!-- forcekit baselines --merge keeps what follows this line: "
                   "analyses written beside the generated tables -->")
"""RESULTS.md's last generated line; a merge (:func:`write_results`) keeps the text after
it"""


def in_registry_order(names) -> list[str]:
    """``names`` in the order :data:`baselines.methods.METHODS` lists them (FORCE, its
    ablations, then the baselines), any other name after them alphabetically: the
    tables' row order, whatever order a merge of separate runs gave."""
    from baselines.methods import METHODS

    rank = {n: i for i, n in enumerate(METHODS)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), n))


def results_markdown(doc: dict[str, dict], settings: dict, notes: list[str],
                     outcomes: dict | None = None, analyses: str = "") -> str:
    """RESULTS.md: settings, the offline and online tables (95 % intervals in brackets),
    the paper's figures, the online trials' outcomes, the training record and ``notes``,
    then :data:`ANALYSES_MARKER` and ``analyses``. doc : :func:`results_doc`'s entries."""
    lines = ["# Baseline results", "",
             "Produced by `make baselines RESULTS=baselines` (`forcekit baselines`): every "
             "method trained from scratch with the same budget on the train split, scored on "
             "the held-out test split (offline) and on the online trials. Figures are "
             "`value [95 % bootstrap interval]`; each metric is defined in "
             "`docs/submitting.md` (`benchmark/registry.py`).", "",
             "## Data and settings", "", "```json", json.dumps(settings, indent=2), "```", ""]
    for proto, wanted in (("offline", OFFLINE_KEYS), ("online", ONLINE_KEYS)):
        keys = _keys(proto, wanted)
        lines += [f"## {proto.capitalize()} protocol", "",
                  "| method | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for name in in_registry_order(doc):
            entry = doc[name]
            lines.append(f"| {name} | " + " | ".join(_cell(entry[proto], k) for k in keys)
                         + " |")
        ref = _reference_row(doc, proto, keys)
        if ref:
            lines.append(ref)
        lines.append("| FORCE paper | " + " | ".join(PAPER[proto].get(k, "") for k in keys)
                     + " |")
        lines.append("")
    lines += outcomes_markdown(outcomes or {})
    lines += ["## Training", "", "| method | frames | frames/s | seconds | final train loss "
              "| final val loss | rollout s | scoring s |", "|---" * 8 + "|"]
    for name in in_registry_order(doc):
        entry = doc[name]
        tr = entry["training"]
        lines.append(f"| {name} | {tr['frames']:,} | {_fmt(tr['motion_frames_per_s'])} | "
                     f"{_fmt(tr['seconds'])} | {_fmt(tr['final_loss'])} | "
                     f"{_fmt(tr['final_val_loss'])} | {_fmt(entry['rollout_seconds'])} | "
                     f"{_fmt(entry['scoring_seconds'])} |")
    lines += ["", "Learning curves (train and validation loss against frames seen): "
              "`figures/<method>.png` beside this file (`curves/` in the output folder); "
              "the paper's Figure 5: `figures/figure5_com_resistance.png`.", ""]
    if notes:
        lines += ["## Findings", ""] + [f"- {n}" for n in notes] + [""]
    lines.append(ANALYSES_MARKER)
    return "\n".join(lines) + ("\n" + analyses.lstrip("\n") if analyses.strip() else "\n")


def merge_earlier(dest: Path, doc: dict, data_hash: str) -> str:
    """Keep in ``doc`` (this run's results.json) the methods of ``dest/results.json``
    that this run did not score, with their online outcomes, each recorded under
    ``settings.separate_calls`` (the code and data it was scored at; an entry the earlier
    file already had is kept as it was); the pairs of two methods neither of which ran
    here are kept too. Returns the analyses after the earlier RESULTS.md's
    :data:`ANALYSES_MARKER` ('' where there are none)."""
    old_path = dest / "results.json"
    if not old_path.exists():
        return ""
    old = json.loads(old_path.read_text())
    ran = set(doc["methods"])
    earlier = old.get("settings", {}).get("separate_calls", {})
    calls = {}
    for name, entry in old.get("methods", {}).items():
        if name in ran:
            continue
        doc["methods"][name] = entry
        if name in old.get("online_outcomes", {}):
            doc["online_outcomes"][name] = old["online_outcomes"][name]
        tr = entry.get("training", {})
        calls[name] = earlier.get(name) or {
            "code_version": tr.get("code_version"),
            "data_hash_differs": tr.get("data_hash") != data_hash,
            "note": f"kept from the earlier results (code {old['settings'].get('code_version')})"}
    for key, m in old.get("paired", {}).items():
        pair = key.split("/")[0].split("-vs-")
        if key not in doc["paired"] and not ran.intersection(pair):
            doc["paired"][key] = m
    if calls:
        doc["settings"]["separate_calls"] = calls
    md = dest / "RESULTS.md"
    text = md.read_text() if md.exists() else ""
    return text.split(ANALYSES_MARKER, 1)[1] if ANALYSES_MARKER in text else ""


REQUIRED_HANDS = {"both": [0, 1], "left": [0], "right": [1]}
"""A trial's ``hands`` -> the wrist columns ([left, right]) it requires."""


OUTCOMES = ("success", "never touched", "touched, not moved", "moved too little or late")
"""Online trial outcomes, in the order the results table shows them."""


def trial_outcome(trial, wrist_dist: np.ndarray, obj_trans: np.ndarray,
                  moved_m: float = 0.05) -> str:
    """Why an online trial succeeded or failed, one of ``OUTCOMES``.

    trial : :class:`benchmark.protocols.Trial`; wrist_dist : (T, 2) m, [left, right]
    wrist to the object's surface; obj_trans : (T, 3) m, world. A trial that is no
    success either never had its required hands on the object (within the success
    test's touch distance), or had them on it while the object stayed within
    ``moved_m`` of its start (for a method with the physics encoding: its force did not
    pass the object-motion test), or moved the object too little or too late.
    """
    from benchmark import metrics

    if metrics.success_time(trial.fps, trial.hands, wrist_dist, obj_trans, trial.action,
                            trial.time_limit_s) is not None:
        return OUTCOMES[0]
    touch_m = inspect.signature(metrics.success_time).parameters["wrist_contact_m"].default
    need = REQUIRED_HANDS[trial.hands]
    if not (np.asarray(wrist_dist)[:, need] < touch_m).all(axis=1).any():
        return OUTCOMES[1]
    o = np.asarray(obj_trans, dtype=np.float64)
    if np.linalg.norm(o - o[0], axis=1).max() < moved_m:
        return OUTCOMES[2]
    return OUTCOMES[3]


def online_outcomes(dataset, online_sub: Path, trials) -> dict[str, dict[str, int]]:
    """Counts of ``OUTCOMES`` over a method's online submission: ``{"all": {...},
    "<action>/<hands>": {...}}`` (hands: both or one)."""
    out: dict[str, dict[str, int]] = {"all": dict.fromkeys(OUTCOMES, 0)}
    for tr, _, ot, wd in trial_motions(dataset, online_sub, trials):
        k = trial_outcome(tr, wd, ot)
        group = f"{tr.action}/{'both' if tr.hands == 'both' else 'one'}"
        out["all"][k] += 1
        out.setdefault(group, dict.fromkeys(OUTCOMES, 0))[k] += 1
    return out


def online_traces(bundle, dataset, trials, seed: int = 0, batch: int = 120) -> dict:
    """Roll a trained method (``bundle``) out on the online ``trials`` as the baselines
    stage does (same seed and batch) and return per trial id what its object-motion test
    saw (:meth:`baselines.common.rollout.Rollout.run`'s ``traces``)."""
    from baselines.common.rollout import Rollout
    from benchmark.controller import online_episode

    roll = Rollout(bundle, dataset, seed)
    eps = [online_episode(t) for t in trials]
    out = {}
    for s in range(0, len(eps), batch):
        chunk = eps[s:s + batch]
        roll.run(chunk)
        out.update({ep.name: tr for ep, tr in zip(chunk, roll.traces, strict=True)})
    return out


def trace_summary(trace: dict, hands: str) -> dict:
    """One online trial's force against its resistance, from its trace
    (:func:`online_traces`): ``touched`` (model frames with every required hand on the
    object), ``held_pct`` (share of those the object moved with the hands), ``drive_ratio``
    (median over those frames of the window's driving force over the resistance; NaN
    where the method has no force), ``first_touch`` (model frame, or -1)."""
    need = REQUIRED_HANDS[hands]
    on = np.asarray(trace["touching"])[:, need].all(axis=1)
    idx = np.flatnonzero(on)
    drive, res = np.asarray(trace["drive_n"]), np.asarray(trace["resistance_n"])
    ratio = drive[idx] / np.maximum(res[idx], 1e-9)
    ratio = ratio[np.isfinite(ratio)]
    return {"touched": int(on.sum()),
            "held_pct": float(100 * np.asarray(trace["held"])[idx].mean()) if idx.size
            else 0.0,
            "drive_ratio": float(np.median(ratio)) if ratio.size else float("nan"),
            "first_touch": int(idx[0]) if idx.size else -1}


def trial_motions(dataset, online_sub: Path, trials):
    """Per trial of an online submission: (trial, joints (T, 22, 3) m world, obj_trans
    (T, 3) m world, wrist distances (T, 2) m to the object's surface), float64."""
    from benchmark import metrics
    from core.rotations import axis_angle_to_matrix

    with np.load(online_sub, allow_pickle=False) as z:
        for tr in trials:
            j = z[f"{tr.trial_id}/joints"].astype(np.float64)
            ot = z[f"{tr.trial_id}/obj_trans"].astype(np.float64)
            rot = axis_angle_to_matrix(z[f"{tr.trial_id}/obj_rot"].astype(np.float64))
            yield tr, j, ot, metrics.wrist_distances(j, dataset.object_mesh(tr.object), rot, ot)


def outcomes_markdown(outcomes: dict[str, dict[str, dict[str, int]]]) -> list[str]:
    """RESULTS.md's table of online outcomes per method (all trials; per kind below)."""
    if not outcomes:
        return []
    lines = ["## Why online trials fail", "",
             "Each online trial's outcome (`baselines/report.py: trial_outcome`): its required "
             "hands never reached the object (within the success test's 12 cm), reached it "
             "but the object did not move (for methods with the physics encoding: their "
             "force did not pass the object-motion test), or moved it too little or too "
             "late.", "", "| method | kind | " + " | ".join(OUTCOMES) + " |",
             "|---" * (len(OUTCOMES) + 2) + "|"]
    for name in in_registry_order(outcomes):
        for kind, counts in outcomes[name].items():
            lines.append(f"| {name} | {kind} | " + " | ".join(str(counts[k]) for k in OUTCOMES)
                         + " |")
    return lines + [""]


CLAIMS = (("offline", "mpjpe_cm"), ("offline", "non_collision_pct"),
          ("offline", "foot_slide_cm"), ("online", "success_rate_pct"),
          ("online", "execution_time_s"))
"""The paper's orderings checked: FORCE better than each baseline on these."""
BASELINE_NAMES = ("nsm", "samp", "interdiff")


def rows_file(folder: Path, name: str, protocol: str) -> Path | None:
    """A method's scoring rows under a run's or a results folder: ``tables/`` (saved
    by the stage), else its submission under ``submissions/`` (scored again); None if
    neither is there."""
    from baselines.stage import slug

    for p in (folder / "tables" / f"{slug(name)}_{protocol}.npz",
              folder / "submissions" / f"{slug(name)}_{protocol}.npz"):
        if p.exists():
            return p
    return None


def _paired(a_rows: Path, b_rows: Path, data: Path) -> dict:
    from benchmark.scoring import compare

    return compare(a_rows, b_rows, data)["metrics"]


def findings(cfg, scores: dict) -> tuple[list[str], dict]:
    """The paper's orderings, each as FORCE - baseline with its paired 95 % interval.

    A baseline this run did not score is paired through the scoring rows an earlier run
    left in the results folder (``<results>/tables``), where they were scored on this
    ground truth (else the note says why it was not paired)."""
    from benchmark import registry
    from core.errors import SchemaError

    notes, pairs = [], {}
    if "force" not in scores:
        return notes, pairs
    out = Path(cfg.out)
    dest = Path(cfg.results) if cfg.results is not None else out
    for b in BASELINE_NAMES:
        for proto in ("offline", "online"):
            a_rows = rows_file(out, "force", proto)
            b_rows = rows_file(out, b, proto) if b in scores else None
            earlier = ""
            if b_rows is None and (dest / "tables").is_dir():
                b_rows = rows_file(dest, b, proto)
                if b_rows is not None:  # named as beside RESULTS.md
                    earlier = f" ({b}'s rows from an earlier run: {b_rows.relative_to(dest)})"
            if a_rows is None or b_rows is None:
                continue
            try:
                m = _paired(a_rows, b_rows, Path(cfg.data))
            except SchemaError as err:
                notes.append(f"FORCE vs {b}, {proto}: not paired: {err}")
                continue
            pairs[f"force-vs-{b}/{proto}"] = m
            for p, key in CLAIMS:
                if p != proto or m.get(key, {}).get("difference") is None:
                    continue
                d, ci = m[key]["difference"], m[key]["ci95"]
                lower = registry.BY_KEY[key].direction == "lower"
                holds = ci is not None and None not in ci and (ci[1] < 0 if lower else ci[0] > 0)
                notes.append(f"FORCE vs {b}, {proto} {key}: difference {d:+.2f} "
                             f"[{_numstr(ci and ci[0], 2)}, {_numstr(ci and ci[1], 2)}] — "
                             + ("FORCE better (interval excludes 0)" if holds else
                                "the paper's ordering does NOT hold here") + earlier)
    return notes, pairs


AGAINST_DATA = ("non_collision_pct", "foot_slide_cm", "foot_slide_cm_s")
"""Offline figures a method is also compared with the data on (the ground truth of the
same test sequences): where FORCE's ordering against a baseline does not hold, whether
either is off the data's own figure says why"""


def against_data(table, keys: tuple[str, ...] = AGAINST_DATA, resamples: int = 1000,
                 seed: int = 0) -> dict[str, dict]:
    """Per metric of ``keys``: the method's figure, the data's on the same rows, and the
    difference (method - data) with its paired 95 % bootstrap interval; also the mean
    foot steps and stance seconds per sequence of both (the per-step foot slide divides
    by the steps the stance detector finds).

    table : a :class:`benchmark.table.Table` of offline scoring rows (with ``gt_``
    columns)."""
    from benchmark.bootstrap import resample_indices

    idx = resample_indices(len(table), resamples, seed)
    out: dict[str, dict] = {}
    for key in keys:
        m = registry.BY_KEY[key]
        a, d = m.compute(table), m.reference(table)
        diff = m.batch(table, idx) - np.asarray(m.data_aggregate(table, idx), np.float64)
        diff = diff[np.isfinite(diff)]
        out[key] = {"method": a, "data": d,
                    "difference": None if a is None or d is None else a - d,
                    "ci95": [float(v) for v in np.percentile(diff, [2.5, 97.5])]
                    if diff.size > 1 else None}
    for col in ("foot_steps", "foot_stance_s"):
        out[col] = {"method": float(np.nanmean(table.col(col))),
                    "data": float(np.nanmean(table.col(f"gt_{col}")))}
    return out


def against_data_note(name: str, comp: dict) -> str:
    """One line of RESULTS.md's findings for an :func:`against_data` comparison."""
    parts = []
    for key in AGAINST_DATA:
        v = comp.get(key)
        if v is None or v["difference"] is None:
            continue
        ci = v["ci95"] or [None, None]
        parts.append(f"{key} {v['method']:.2f} against {v['data']:.2f}, "
                     f"{v['difference']:+.2f} [{_numstr(ci[0], 2)}, {_numstr(ci[1], 2)}]")
    steps, stance = comp["foot_steps"], comp["foot_stance_s"]
    return (f"{name} against the data (the same test sequences, offline): " + "; ".join(parts)
            + f"; per sequence {steps['method']:.1f} steps over {stance['method']:.1f} s of "
            f"stance, the data's {steps['data']:.1f} over {stance['data']:.1f} s")


def method_seconds(entry: dict) -> float:
    """A method's training, rollout and scoring seconds: of a score (this run's) or of
    a :func:`results_doc` entry (results.json's, merged ones included)."""
    return (entry["training"]["seconds"] + (entry.get("rollout_seconds") or 0)
            + (entry.get("scoring_seconds") or 0) + (entry.get("sweep_seconds") or 0))


def diversity_note(methods: dict[str, dict]) -> str | None:
    """Which method's online diversity is the closest to the data's, over every method
    of ``methods`` (:func:`results_doc`'s entries, those merged from earlier runs
    included); None without FORCE's or the data's figure."""
    force = methods.get("force", {}).get("online", {})
    data_div = (force.get("dataset") or {}).get("diversity")
    if data_div is None or force.get("diversity") is None:
        return None
    div = {n: e["online"].get("diversity") for n, e in methods.items()}
    gaps = {n: abs(v - data_div) for n, v in div.items() if v is not None}
    best = min(gaps, key=gaps.get)
    return (f"online diversity closest to the data's ({data_div:.3f} m) over the "
            f"{len(gaps)} methods: {best} ({div[best]:.3f}); FORCE {force['diversity']:.3f}")


def write_results(cfg, ds, scores: dict, trials, seconds: float) -> dict[str, Path]:
    """results.json, RESULTS.md (in ``cfg.results`` or ``cfg.out``), the report and
    Figure 5 from the finished methods' ``scores``; returns their paths."""
    from baselines.plots import plot_com_resistance
    from baselines.stage import slug, split_names
    from benchmark.report import write_reports
    from core.atomic_io import atomic_write_json, atomic_write_text
    from core.provenance import code_version, cpu_model

    out = Path(cfg.out)
    notes, pairs = findings(cfg, scores)
    fig5 = None
    if "force" in scores:
        from baselines import com_response as cr

        sub = out / "submissions"
        labelled = {"data (all sequences)": cr.data_series(ds),
                    "FORCE, test split (offline)": cr.offline_series(
                        sub / f"{slug('force')}_offline.npz", cfg.data),
                    "FORCE, online trials": cr.online_series(
                        ds, sub / f"{slug('force')}_online.npz", trials.trials)}
        if (sweep := sub / f"{slug('force')}_sweep.npz").exists():
            labelled["FORCE, online trials, resistance swept"] = cr.online_series(
                ds, sweep, cr.sweep_trials(trials.trials, trials.capacity_N))
        fig5 = plot_com_resistance(labelled, out / "figure5_com_resistance.png")
        notes += [cr.finding(label, cr.response(series)) for label, series in labelled.items()]
    outcomes = {n: online_outcomes(ds, p, trials.trials) for n in scores
                if (p := out / "submissions" / f"{slug(n)}_online.npz").exists()}
    paths = write_reports([s[p] for s in scores.values() for p in ("offline", "online")],
                          out / "report")
    dest = Path(cfg.results) if cfg.results is not None else out
    model, simd = cpu_model()
    settings = {"data": str(cfg.data), "train": to_dict(cfg.train), "seed": cfg.seed,
                "force_horizons_s": list(cfg.force_horizons_s),
                "sequences": {s: len(ds.split(s)) for s in ("train", "val", "test")
                              if split_names(ds, s)},
                "code_version": code_version(),
                "processor": {"model": model, "simd": simd, "cpus": os.cpu_count()},
                "wall_seconds_this_run": round(seconds, 1),
                "method_seconds_total": round(sum(map(method_seconds, scores.values())), 1)}
    doc = {"settings": settings, "methods": results_doc(scores), "paired": pairs,
           "findings": notes, "online_outcomes": outcomes}
    if dest.resolve() != out.resolve():  # the figures travel with the results
        from core.atomic_io import atomic_write_bytes

        figures = [out / "curves" / f"{slug(n)}.png" for n in scores] + ([fig5] if fig5 else [])
        for f in figures:
            if f.exists():
                atomic_write_bytes(dest / "figures" / f.name, f.read_bytes())
        for n in scores:  # and the scoring rows, to pair later runs with (findings)
            for proto in ("offline", "online"):
                f = out / "tables" / f"{slug(n)}_{proto}.npz"
                if f.exists():
                    atomic_write_bytes(dest / "tables" / f.name, f.read_bytes())
    analyses = ""
    if getattr(cfg, "merge", False):
        from benchmark.data import split_hash

        analyses = merge_earlier(dest, doc, split_hash(ds, "train"))
    if (div_note := diversity_note(doc["methods"])) is not None:
        notes.append(div_note)  # over the merged methods too
    from benchmark.scoring import scored_rows
    from core.errors import SchemaError

    doc["against_data"] = {}
    for name in ("force",) + BASELINE_NAMES:  # over the merged methods' rows too
        rows = rows_file(out, name, "offline") if name in scores else None
        rows = rows or rows_file(dest, name, "offline")
        if name not in doc["methods"] or rows is None:
            continue
        try:
            comp = against_data(scored_rows(rows, cfg.data)[1])
        except SchemaError as err:
            notes.append(f"{name} against the data: not compared: {err}")
            continue
        doc["against_data"][name] = comp
        notes.append(against_data_note(name, comp))
    atomic_write_json(dest / "results.json", doc)
    atomic_write_text(dest / "RESULTS.md", results_markdown(
        doc["methods"], doc["settings"], notes, doc["online_outcomes"], analyses))
    return {"results": dest / "results.json", "markdown": dest / "RESULTS.md",
            "report": paths["markdown"], "figure5": fig5}


def _numstr(v, digits: int = 0) -> str:
    return "–" if v is None else f"{v:.{digits}f}"
