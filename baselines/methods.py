"""The methods that ship with the benchmark: FORCE, its ablations, and the
baselines of the FORCE paper's comparison, as settings of shared parts.

| method | network | physics inputs | contacts (CNet + arm IK) |
|---|---|---|---|
| force | MNet: 8 experts, gating 128, experts 512 | force, resistance, contacts | yes |
| force-no-physics | MNet | none | yes |
| force-no-contact | MNet | force, resistance, contacts | no |
| force-no-resistance | MNet | force, contacts | yes |
| nsm | 10 experts, phase-gated | none | no |
| nsm+ | 10 experts | resistance, contacts | no |
| samp | conditional VAE over 6 experts, scheduled sampling | none | no |
| samp+ | as samp | resistance, contacts | no |
| interdiff | diffusion over 8-frame windows + interaction correction | none | no |

FORCE and its three ablations train with scheduled sampling (``scheduled``), as SAMP
does (since baselines stage 11).

Experiments (``MethodSpec.experiment``: trained and scored when named, ``make baselines
METHODS=force-1step``, not part of the default comparison):

| method | what it tests |
|---|---|
| force-1step | FORCE trained one step ahead from the data's own state (FORCE's training until
  baselines stage 11; force-ss was the experiment that trained it as SAMP is) |

(results: ``baselines/experiments/``)
"""

from __future__ import annotations

from dataclasses import dataclass

from core.errors import ConfigError


@dataclass(frozen=True)
class MethodSpec:
    """One method's architecture and run-time behaviour."""

    name: str
    family: str
    """moe (FORCE, NSM) | cvae (SAMP) | diffusion (InterDiff)"""
    physics: str = "none"
    """which physics features it sees (features.PHYSICS_MODES)"""
    contacts: bool = False
    """FORCE's contact network and arm inverse kinematics at run time"""
    experts: int = 8
    hidden: int = 512
    gate_hidden: int = 128
    latent: int = 32
    window: int = 8
    diffusion_steps: int = 50
    sample_steps: int = 10
    scheduled_clip: int = 8
    """frames of a scheduled-sampling clip (SAMP; the mixtures of experts with ``scheduled``)"""
    scheduled_max: float = 0.5
    """largest probability of feeding back the network's own prediction (reached at two
    thirds of training)"""
    scheduled: bool = False
    """mixture of experts: train over clips through its own predictions (scheduled
    sampling) instead of one step ahead from the data"""
    resistance_known: bool = False
    """the resistance input is the task's, from the episode's first frame on (the data's:
    a sequence's largest resistance; online: the trial's), instead of the resistance
    felt on contact frames only (0 before the hands touch). In the data the lean against
    a heavy load starts before the hands touch the object, so a network that feels the
    resistance only on contact has nothing to set its approach by (baselines stage 12)"""
    gate_inputs: str = "phase"
    """mixture of experts: the input parts (``features.input_layout`` names, comma-separated)
    the gating network sees: the phase (the local phases of the PAE) by default, as NSM's
    and SAMP's; FORCE's and force-no-contact's (since baselines stage 12) also the action
    (``goal``) and the resistance, so the blend of experts changes with the load: with
    the phase alone FORCE's lean did not follow the resistance (Figure 5, swept r 0.03),
    with the three it does (0.48; pushes 0.69)"""
    history_noise: float = 0.0
    """mixture of experts: Gaussian noise of this standard deviation (in normalised units)
    added in training to each clip's first pose, velocity and rotation inputs, so the
    network has to take the motion from its other inputs too (0: none)"""
    experiment: bool = False
    """an experiment: trained and scored when named, not in the default comparison"""
    description: str = ""
    paper: str = ""
    """the citation the leaderboard shows"""
    url: str = ""
    """the paper's link (the server's seeded baseline entries carry it)"""

    @property
    def force_gated(self) -> bool:
        """Whether the object moves only when the predicted force overcomes the resistance."""
        from baselines.common.features import has_force

        return has_force(self.physics)


FORCE_PAPER = "FORCE: Physics-aware Human-object Interaction (3DV 2025)"
FORCE_URL = "https://arxiv.org/abs/2403.11237"
NSM_PAPER, NSM_URL = "Starke et al., SIGGRAPH Asia 2019", "https://doi.org/10.1145/3355089.3356505"
SAMP_PAPER, SAMP_URL = "Hassan et al., ICCV 2021", "https://samp.is.tue.mpg.de/"
INTERDIFF_PAPER, INTERDIFF_URL = "Xu et al., ICCV 2023", "https://arxiv.org/abs/2308.16905"
METHODS = {m.name: m for m in [
    MethodSpec("force", "moe", "full", True, scheduled=True, resistance_known=True,
               gate_inputs="phase,goal,resistance",
               description="FORCE: MNet with the intuitive-physics encoding (the task's "
               "resistance known from the start), CNet contacts and arm IK, trained with "
               "scheduled sampling", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-1step", "moe", "full", True, experiment=True,
               description="FORCE trained one step ahead (experiment; FORCE until stage 11)",
               paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-phase-gate", "moe", "full", True, scheduled=True, resistance_known=True,
               experiment=True, description="FORCE with its gating on the phase alone "
               "(experiment; stage 12's first run)", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-history-noise", "moe", "full", True, scheduled=True,
               resistance_known=True, history_noise=1.0, experiment=True,
               description="FORCE gated on the phase alone, its motion history noised in "
               "training (experiment)", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-no-physics", "moe", "none", True, scheduled=True,
               description="FORCE without the physics encoding", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-no-contact", "moe", "full", False, scheduled=True, resistance_known=True,
               gate_inputs="phase,goal,resistance",
               description="FORCE without contact prediction", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("force-no-resistance", "moe", "no-resistance", True, scheduled=True,
               description="FORCE without the resistance input", paper=FORCE_PAPER, url=FORCE_URL),
    MethodSpec("nsm", "moe", "none", False, experts=10, description="Neural State Machine: "
               "phase-gated mixture of 10 experts", paper=NSM_PAPER, url=NSM_URL),
    MethodSpec("nsm+", "moe", "resistance-contacts", False, experts=10,
               description="NSM with resistance and binary contacts (FORCE paper's variant)",
               paper=NSM_PAPER, url=NSM_URL),
    MethodSpec("samp", "cvae", "none", False, experts=6, description="SAMP: conditional VAE "
               "over a mixture of experts, scheduled sampling",
               paper=SAMP_PAPER, url=SAMP_URL),
    MethodSpec("samp+", "cvae", "resistance-contacts", False, experts=6,
               description="SAMP with resistance and binary contacts (FORCE paper's variant)",
               paper=SAMP_PAPER, url=SAMP_URL),
    MethodSpec("interdiff", "diffusion", "none", False, description="InterDiff: diffusion "
               "over short future windows with interaction correction",
               paper=INTERDIFF_PAPER, url=INTERDIFF_URL),
]}


"""Every method by name: the shipped ones, then any added with :func:`register_method`."""


def register_method(spec: MethodSpec) -> MethodSpec:
    """Add a method (a plug-in's, a test's): it is then trained by ``forcekit train NAME``
    and listed in ``forcekit train --help``. Its family must be registered
    (:mod:`baselines.families`) by the time it is trained."""
    if not spec.name or any(c.isspace() for c in spec.name):
        raise ConfigError(f"method name {spec.name!r}: a non-empty word")
    METHODS[spec.name] = spec
    return spec


def comparison() -> list[str]:
    """The methods of the default comparison (``make baselines``): every registered one
    but the experiments."""
    return [name for name, spec in METHODS.items() if not spec.experiment]


def method(name: str) -> MethodSpec:
    """The method ``name`` (its family checked to be registered)."""
    from baselines.families import family

    try:
        spec = METHODS[name]
    except KeyError:
        raise ConfigError(f"unknown method {name!r}: one of {', '.join(METHODS)}") from None
    family(spec.family)
    return spec


def about(name: str) -> dict:
    """What the leaderboard says of a method: description, paper, url, family."""
    spec = METHODS[name]
    return {"description": spec.description, "paper": spec.paper, "url": spec.url,
            "family": spec.family}


def methods_help() -> str:
    """One line per method (name, family, description): ``--help``'s list."""
    from baselines.families import family

    lines = []
    for spec in METHODS.values():
        fam = family(spec.family)
        tag = ", experiment" if spec.experiment else ""
        lines.append(f"{spec.name} ({fam.name}{tag}): {spec.description or fam.description}")
    return "methods (baselines/methods.py, register_method):\n  " + "\n  ".join(lines)
