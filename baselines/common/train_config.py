"""Training settings of the shipped methods, apart from the trainer so that reading
them (the CLI builds its options from them) costs no torch import."""

from __future__ import annotations

from dataclasses import dataclass

from core.config import option


@dataclass
class TrainConfig:
    """Training settings (the defaults are the paper's optimiser settings)."""

    epochs: int = option(20, "passes over the training samples")
    batch_size: int = option(32, "samples per optimiser step")
    lr: float = option(1e-4, "initial learning rate (Adam), decayed by a cosine")
    lr_min: float = option(5e-6, "final learning rate")
    seed: int = option(0, "seed of initialisation, sample order and noise")
    pae_epochs: int = option(8, "passes of the phase autoencoder")
    pae_lr: float = option(1e-3, "learning rate of the phase autoencoder")
    samples_per_epoch: int = option(0, "cap on samples per pass (0: all), for small runs")
    budget_frames: int = option(0, "training frames of the motion network (0: ``epochs`` "
                                "passes); overrides epochs")
    val_split: str = option("val", "split for the validation loss ('' or a missing split: "
                            "none)")
    val_samples: int = option(2048, "validation samples the loss is measured on")
    curve_points: int = option(20, "points of the recorded learning curve")
    force_input_jitter: float = option(
        0.0, "share (0 to 1) of training samples whose human-force input window is scaled by a "
        "factor drawn from [0, 1.5] (targets unchanged), so that a method fed its own "
        "force estimate online does not just copy it (methods with a force input only; "
        "0.5 measured on the full release (rollout stage v4): FORCE's online success "
        "34.2 -> 44.2 %, "
        "paired difference +10.0 [0.0, 19.2], jerk 84 -> 127 m/s^3, so not the default)")
    device: str = option("cpu", "torch device: cpu | cuda (a GPU where one exists)")
    threads: int = option(0, "torch CPU threads (0: torch's default)", affects_output=False)
