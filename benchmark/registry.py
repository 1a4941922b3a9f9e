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
from benchmark.table import Table, correlation, finite_mean, ratio

Aggregate = Callable[[Table, np.ndarray], np.ndarray]
"""(table, idx) -> the figure for the rows ``idx`` (N,), or for each row of a batch of
resamples (B, N) at once: an array of shape idx.shape[:-1], NaN where undefined."""


def _scalar(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


@dataclass(frozen=True)
class Metric:
    """One benchmark figure.

    direction : ``lower`` / ``higher`` is better, or ``data`` (closest to the
    data's own figure is best: diversity, correlation); aggregate : the figure of a
    set of rows (a bootstrap resample is an index array that may repeat rows);
    data_aggregate : the data's own figure on the same rows, or None.
    """

    key: str
    label: str
    unit: str
    direction: str
    protocols: tuple[str, ...]
    aggregate: Aggregate
    doc: str
    data_aggregate: Aggregate | None = None
    leaderboard: bool = True

    def compute(self, table: Table, idx: np.ndarray | None = None) -> float | None:
        """The figure of the rows ``idx`` (default all), None where undefined."""
        return _scalar(self.aggregate(table, table.all if idx is None else np.asarray(idx)))

    def batch(self, table: Table, idx: np.ndarray) -> np.ndarray:
        """(B,) figures of B resamples, idx : (B, N); NaN where undefined."""
        return np.asarray(self.aggregate(table, idx), dtype=np.float64).reshape(len(idx))

    def reference(self, table: Table) -> float | None:
        """The data's own figure on all rows (None without one)."""
        if self.data_aggregate is None:
            return None
        return _scalar(self.data_aggregate(table, table.all))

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
    return lambda t, i: 100.0 * finite_mean(t.col(key)[i])


def _feasibility(expected: str, achieved: str) -> Aggregate:
    def f(t: Table, i: np.ndarray) -> np.ndarray:
        e, a = t.col(expected)[i], t.col(achieved)[i]
        ok = np.isfinite(e) & np.isfinite(a)
        return 100.0 * ratio(np.where(ok, (e == a).astype(float), np.nan), ok.astype(float))
    return f


def _correlation(x: str, y: str) -> Aggregate:
    return lambda t, i: correlation(t.col(x)[i], t.col(y)[i])


def _contact(kind: str, prefix: str = "") -> Aggregate:
    def f(t: Table, i: np.ndarray) -> np.ndarray:
        tp, fp, fn = (t.col(f"{prefix}contact_{c}")[i] for c in ("tp", "fp", "fn"))
        den = {"precision": tp + fp, "recall": tp + fn, "f1": 2 * tp + fp + fn}[kind]
        return ratio((2 if kind == "f1" else 1) * tp, den, 100.0)
    return f


def _apd(name: str) -> Aggregate:
    def f(t: Table, i: np.ndarray) -> np.ndarray:
        if name not in t.motions:
            return np.full(i.shape[:-1], np.nan)
        dist, groups = t.motions[name]
        if name != "pred":  # the data's own set is not the rows: it is not resampled
            v = apd(dist, groups)
            return np.full(i.shape[:-1], np.nan if v is None else v)
        rows = i.reshape(-1, i.shape[-1])
        out = [apd(dist, groups, r) for r in rows]
        return np.array([np.nan if v is None else v for v in out]).reshape(i.shape[:-1])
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
           "horizontal travel of the planted foot per step (benchmark.footslide: a stance, "
           "standing cut into 1 s steps), pooled: "
           "all steps' travel over the number of steps",
           data_aggregate=_pooled("gt_foot_travel_m", "gt_foot_steps", 100.0)),
    Metric("foot_slide_cm_s", "Planted-foot motion", "cm/s", "lower", BOTH,
           _pooled("foot_travel_m", "foot_stance_s", 100.0),
           "planted-foot travel over the total stance time (cannot be lowered by chopping "
           "stances)", data_aggregate=_pooled("gt_foot_travel_m", "gt_foot_stance_s", 100.0)),
    Metric("jerk_m_s3", "Jerk", "m/s³", "lower", BOTH, _mean("jerk_m_s3"),
           "mean magnitude of the joints' third derivative on the motion resampled to 30 Hz "
           "(benchmark.metrics.jerk); jitter shows here", data_aggregate=_mean("gt_jerk_m_s3")),
    Metric("non_collision_pct", "Non-collision", "%", "higher", BOTH,
           _mean("non_collision_pct"),
           "share of frames without body-object penetration deeper than 2 cm (needs poses)",
           data_aggregate=_mean("gt_non_collision_pct")),
    Metric("penetration_cm", "Penetration", "cm", "lower", BOTH, _mean("penetration_cm"),
           "mean over frames of the deepest skin vertex inside the object (needs poses)",
           data_aggregate=_mean("gt_penetration_cm")),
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
           data_aggregate=_contact("precision", "gt_"), leaderboard=False),
    Metric("contact_recall_pct", "Contact recall", "%", "higher", OFF, _contact("recall"),
           "as contact precision", data_aggregate=_contact("recall", "gt_"), leaderboard=False),
    Metric("contact_f1_pct", "Contact F1", "%", "higher", OFF, _contact("f1"),
           "harmonic mean of contact precision and recall",
           data_aggregate=_contact("f1", "gt_")),
    Metric("diversity", "Diversity (APD)", "m", "data", BOTH, _apd("pred"),
           "average pairwise distance between the motions of one action (benchmark.apd), "
           "mean over actions", data_aggregate=_apd("data")),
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
           "its resistance", data_aggregate=_correlation("resistance_N", "gt_com_shift_m")),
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
    return {m.key: m.compute(table, idx) for m in for_protocol(protocol)}


def references(table: Table, protocol: str) -> dict:
    """The data's own figure of every metric that has one."""
    return {m.key: m.reference(table) for m in for_protocol(protocol)
            if m.data_aggregate is not None}
