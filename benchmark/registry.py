"""The benchmark's metrics, each declared once: key, label, unit, direction, the
protocols it belongs to, how it aggregates the scoring rows, and the data's own
figure by the same definition. Scoring, the confidence intervals, ``forcekit
compare``, the reports, the CLI, the baselines' tables, the server's score job
and its leaderboard all read this registry.

Row fields (one row per test sequence offline, per trial online) are written by
:mod:`benchmark.scoring`; ``gt_*`` fields are the ground truth's own values of the
same sequence on the same body model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from benchmark.apd import apd
from benchmark.metrics import pearson
from benchmark.table import Table, finite_mean, ratio

Aggregate = Callable[[Table, np.ndarray], "float | None"]


@dataclass(frozen=True)
class Metric:
    """One benchmark figure.

    direction : ``lower`` / ``higher`` is better, or ``data`` (closest to the
    data's own figure is best: diversity, correlation); compute : the figure of a
    set of rows (a bootstrap resample is an index array); reference : the data's
    own figure on the same rows, or None.
    """

    key: str
    label: str
    unit: str
    direction: str
    protocols: tuple[str, ...]
    compute: Aggregate
    doc: str
    reference: Aggregate | None = None
    leaderboard: bool = True

    @property
    def lower_is_better(self) -> bool:
        return self.direction == "lower"

    @property
    def header(self) -> str:
        """The label with its unit, e.g. ``Foot slide (cm/step)``."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    @property
    def arrow(self) -> str:
        return {"lower": "↓", "higher": "↑", "data": "→ data"}.get(self.direction, "")


def _mean(key: str) -> Aggregate:
    return lambda t, i: finite_mean(t.col(key)[i])


def _rel(key: str) -> Aggregate:
    return lambda t, i: finite_mean(t.col(key)[i] - t.col(f"gt_{key}")[i])


def _pooled(num: str, den: str, scale: float) -> Aggregate:
    return lambda t, i: ratio(t.col(num)[i], t.col(den)[i], scale)


def _pct_true(key: str) -> Aggregate:
    return lambda t, i: (None if not len(i) else float(100.0 * np.nanmean(t.col(key)[i])))


def _feasibility(expected: str, achieved: str) -> Aggregate:
    def f(t: Table, i: np.ndarray) -> float | None:
        e, a = t.col(expected)[i], t.col(achieved)[i]
        ok = np.isfinite(e) & np.isfinite(a)
        return float(100.0 * np.mean(e[ok] == a[ok])) if ok.any() else None
    return f


def _correlation(x: str, y: str) -> Aggregate:
    def f(t: Table, i: np.ndarray) -> float | None:
        a, b = t.col(x)[i], t.col(y)[i]
        ok = np.isfinite(a) & np.isfinite(b)
        return pearson(a[ok].tolist(), b[ok].tolist())
    return f


def _contact(kind: str, prefix: str = "") -> Aggregate:
    def f(t: Table, i: np.ndarray) -> float | None:
        tp, fp, fn = (np.nansum(t.col(f"{prefix}contact_{c}")[i]) for c in ("tp", "fp", "fn"))
        if kind == "precision":
            d, n = tp + fp, tp
        elif kind == "recall":
            d, n = tp + fn, tp
        else:
            d, n = 2 * tp + fp + fn, 2 * tp
        if not np.isfinite(t.col(f"{prefix}contact_tp")[i]).any() or d == 0:
            return None
        return float(100.0 * n / d)
    return f


def _apd(name: str) -> Aggregate:
    def f(t: Table, i: np.ndarray) -> float | None:
        if name not in t.motions:
            return None
        dist, groups = t.motions[name]
        # the data's own set is not the rows: it is not resampled with them
        return apd(dist, groups, i if name == "pred" else None)
    return f


OFF, ON, BOTH = ("offline",), ("online",), ("offline", "online")

METRICS: tuple[Metric, ...] = (
    Metric("mpjpe_cm", "MPJPE", "cm", "lower", OFF, _mean("mpjpe_cm"),
           "mean joint position error over frames and the 22 joints, best of the S samples; "
           "averaged over sequences"),
    Metric("mpjpe_root_relative_cm", "Root-rel. MPJPE", "cm", "lower", OFF,
           _mean("mpjpe_root_relative_cm"), "MPJPE after subtracting the pelvis from both"),
    Metric("success_rate_pct", "Success", "%", "higher", ON, _pct_true("success"),
           "share of trials where, within 10 s, the required hands touch the object and it "
           "has moved 20 cm (carry: or been lifted 10 cm) since they first touched it"),
    Metric("execution_time_s", "Exec. time", "s", "lower", ON, _mean("execution_time_s"),
           "seconds until success, over the successful trials"),
    Metric("foot_slide_cm", "Foot slide", "cm/step", "lower", BOTH,
           _pooled("foot_travel_m", "foot_steps", 100.0),
           "horizontal travel of the planted foot per step (benchmark.footslide), pooled: "
           "all steps' travel over the number of steps",
           reference=_pooled("gt_foot_travel_m", "gt_foot_steps", 100.0)),
    Metric("foot_slide_cm_s", "Planted-foot motion", "cm/s", "lower", BOTH,
           _pooled("foot_travel_m", "foot_stance_s", 100.0),
           "planted-foot travel over the total stance time (cannot be lowered by chopping "
           "stances)", reference=_pooled("gt_foot_travel_m", "gt_foot_stance_s", 100.0)),
    Metric("jerk_m_s3", "Jerk", "m/s³", "lower", BOTH, _mean("jerk_m_s3"),
           "mean magnitude of the joints' third derivative on the motion resampled to 30 Hz "
           "(benchmark.metrics.jerk); jitter shows here", reference=_mean("gt_jerk_m_s3")),
    Metric("non_collision_pct", "Non-collision", "%", "higher", BOTH,
           _mean("non_collision_pct"),
           "share of frames without body-object penetration deeper than 2 cm (needs poses)",
           reference=_mean("gt_non_collision_pct")),
    Metric("penetration_cm", "Penetration", "cm", "lower", BOTH, _mean("penetration_cm"),
           "mean over frames of the deepest skin vertex inside the object (needs poses)",
           reference=_mean("gt_penetration_cm")),
    Metric("non_collision_rel_pct", "Non-collision vs data", "pp", "higher", OFF,
           _rel("non_collision_pct"),
           "submission minus ground truth on the same sequences and body model"),
    Metric("penetration_rel_cm", "Penetration vs data", "cm", "lower", OFF,
           _rel("penetration_cm"),
           "submission minus ground truth on the same sequences and body model"),
    Metric("contact_precision_pct", "Contact precision", "%", "higher", OFF,
           _contact("precision"),
           "hand-object contact (wrist within 10 cm of the surface) against the ground "
           "truth's contact labels, pooled over frames and hands",
           reference=_contact("precision", "gt_"), leaderboard=False),
    Metric("contact_recall_pct", "Contact recall", "%", "higher", OFF, _contact("recall"),
           "as contact precision", reference=_contact("recall", "gt_"), leaderboard=False),
    Metric("contact_f1_pct", "Contact F1", "%", "higher", OFF, _contact("f1"),
           "harmonic mean of contact precision and recall",
           reference=_contact("f1", "gt_")),
    Metric("diversity", "Diversity (APD)", "m", "data", BOTH, _apd("pred"),
           "average pairwise distance between the motions of one action (benchmark.apd), "
           "mean over actions", reference=_apd("data")),
    Metric("sample_diversity", "Sample diversity", "m", "data", OFF,
           _mean("sample_diversity"),
           "mean pairwise distance between the S samples of one sequence (S >= 2)",
           leaderboard=False),
    Metric("force_feasibility_pct", "Force feasibility", "%", "higher", BOTH,
           _feasibility("expected_success", "achieved_success"),
           "share of sequences / trials whose outcome matches physics"),
    Metric("com_resistance_r", "CoM–resistance r", "", "data", OFF,
           _correlation("resistance_N", "com_shift_m"),
           "Pearson r between each sequence's centre-of-mass shift towards the object and "
           "its resistance", reference=_correlation("resistance_N", "gt_com_shift_m")),
)
BY_KEY = {m.key: m for m in METRICS}


def for_protocol(protocol: str) -> tuple[Metric, ...]:
    return tuple(m for m in METRICS if protocol in m.protocols)


def keys(protocol: str | None = None) -> tuple[str, ...]:
    return tuple(m.key for m in METRICS if protocol is None or protocol in m.protocols)


def leaderboard(protocol: str) -> tuple[Metric, ...]:
    """Leaderboard columns; the first is the default ranking."""
    return tuple(m for m in for_protocol(protocol) if m.leaderboard)


def compute_all(table: Table, protocol: str, idx: np.ndarray | None = None) -> dict:
    idx = table.all if idx is None else idx
    return {m.key: m.compute(table, idx) for m in for_protocol(protocol)}


def references(table: Table, protocol: str) -> dict:
    return {m.key: m.reference(table, table.all) for m in for_protocol(protocol)
            if m.reference is not None}
