"""The benchmark's two reference methods as library code: the ground-truth replay
(the data's own figures, the bound from above) and constant velocity (the naive bound
from below), run on a split or the online trials into submissions and scored.
``forcekit benchmark reference`` and the demo call these."""

from __future__ import annotations

from pathlib import Path

from benchmark.controller import (
    ConstantVelocity,
    Episode,
    GroundTruthReplay,
    online_episode,
    run_protocol,
)
from benchmark.data import Dataset
from core.atomic_io import atomic_save_npz
from core.errors import ConfigError

REFERENCES = ("gt-replay", "constant-velocity")
PROTOCOLS = ("offline", "online")


def reference_controller(method: str, ds: Dataset):
    """The controller of reference ``method`` (one of :data:`REFERENCES`)."""
    if method == "gt-replay":
        return GroundTruthReplay(ds)
    if method == "constant-velocity":
        return ConstantVelocity()
    raise ConfigError(f"unknown reference method {method!r}: one of {', '.join(REFERENCES)}")


def episodes(ds: Dataset, protocol: str, split: str = "test") -> list[Episode]:
    """The offline protocol's episodes (one per sequence of ``split``) or the online
    protocol's (one per trial)."""
    if protocol == "offline":
        from benchmark.inputs import offline_episodes

        return offline_episodes(ds, split)
    if protocol == "online":
        from benchmark.scoring import online_trials

        return [online_episode(t) for t in online_trials(ds).trials]
    raise ConfigError(f"unknown protocol {protocol!r}: one of {', '.join(PROTOCOLS)}")


def write_reference(method: str, ds: Dataset, protocol: str, out: Path,
                    split: str = "test") -> tuple[Path, int]:
    """Run reference ``method`` on ``protocol`` and write its submission to ``out``;
    returns (path, episodes)."""
    ctl = reference_controller(method, ds)
    eps = episodes(ds, protocol, split)
    arrays = run_protocol(ctl, eps, protocol, {"reference": "true", "split": split})
    return atomic_save_npz(out, arrays), len(eps)


def score_references(data: Path, out: Path, split: str = "test",
                     protocols: tuple[str, ...] = PROTOCOLS) -> list[dict]:
    """Both references on ``protocols`` (default both): submissions
    ``<out>/<method>_<protocol>.npz`` and their scores (:func:`benchmark.scoring.score`),
    in that order."""
    from benchmark.scoring import score

    ds = Dataset(data)
    scores = []
    for method in REFERENCES:
        slug = reference_controller(method, ds).name.replace(" ", "-")
        for protocol in protocols:
            path, _ = write_reference(method, ds, protocol, Path(out) / f"{slug}_{protocol}.npz",
                                      split)
            scores.append(score(path, data, split))
    return scores
