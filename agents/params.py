"""Parameters of the experts, the meta-controller and the run, and the two presets.

Every default is the paper's (Dromnelle et al. 2020, "General information": MF alpha = 0.6,
gamma = 0.9, tau = 0.02; MB gamma = 0.95, N = 6; the MC's tau as the experts'; eta = 7). The
``public-code`` preset switches at once every point where the paper's public implementation, which
produced its figures, differs from its text (SPEC, "Two presets"). Fields name the paper's
symbols; each carries a one-line doc.
"""

from __future__ import annotations

import math
import sys
import typing
from dataclasses import dataclass, field, fields, replace
from typing import Literal

from metanav.agents.errors import AgentOptionError

__all__ = [
    "PRESETS",
    "GateParams",
    "MBParams",
    "MCParams",
    "MFParams",
    "Preset",
    "ReliabilityParams",
    "RunRules",
    "VOIParams",
    "field_choices",
    "preset",
]

#: How an expert remembers which state is rewarded.
#: "latest": a state is rewarded while its latest arrival paid r > 0 (paper);
#: "single": one rewarded state at a time, replaced only when a reward is paid elsewhere (public).
GoalMemory = Literal["latest", "single"]

#: The largest x whose exp(x) is a finite float (about 709.78): a larger exponent overflows,
#: which CPython's math.exp raises and the compiled kernel turns into inf.
EXP_LIMIT = math.log(sys.float_info.max)


_CHOICES: dict[type, dict[str, tuple[object, ...]]] = {}


def field_choices(record: type) -> dict[str, tuple[object, ...]]:
    """The fields of the record class ``record`` typed ``Literal[...]``, and their choices."""
    if record not in _CHOICES:  # the hints are resolved once per class
        hints = typing.get_type_hints(record)
        _CHOICES[record] = {
            f.name: typing.get_args(hints[f.name])
            for f in fields(record)
            if typing.get_origin(hints[f.name]) is Literal
        }
    return _CHOICES[record]


_NUMBERS: dict[type, dict[str, type]] = {}


def _number_fields(record: type) -> dict[str, type]:
    """The fields of ``record`` typed ``float`` or ``int``, and their type."""
    if record not in _NUMBERS:
        hints = typing.get_type_hints(record)
        _NUMBERS[record] = {
            f.name: hints[f.name] for f in fields(record) if hints[f.name] in (float, int)
        }
    return _NUMBERS[record]


def _check_choices(record: object) -> None:
    """Refuse a number field's value that is not a number (``alpha='0.5'``: the domain checks
    would fail on the comparison instead), and a Literal field's that is not one of its
    choices."""
    for name, kind in _number_fields(type(record)).items():
        value = getattr(record, name)
        allowed = (int,) if kind is int else (int, float)
        if isinstance(value, bool) or not isinstance(value, allowed):
            msg = f"{name}={value!r} must be {'an integer' if kind is int else 'a number'}"
            raise AgentOptionError(name, msg)
    for name, choices in field_choices(type(record)).items():
        value = getattr(record, name)
        if value not in choices:
            listed = ", ".join(repr(c) for c in choices)
            msg = f"{name}={value!r} must be one of {listed}"
            raise AgentOptionError(name, msg)


def _require(ok: bool, name: str, value: object, domain: str) -> None:
    """Refuse ``name=value`` outside ``domain`` (written out, with the formula that needs it)."""
    if not ok:
        msg = f"{name}={value!r} must be {domain}"
        raise AgentOptionError(name, msg)


def _rate(name: str, value: float) -> None:
    _require(0.0 <= value <= 1.0, name, value, "a filter rate between 0 and 1")


def _finite(name: str, value: float) -> None:
    _require(math.isfinite(value), name, value, "a finite number")


def _positive(name: str, value: float, why: str) -> None:
    _require(0.0 < value < math.inf, name, value, f"a positive finite number ({why})")


@dataclass(frozen=True)
class MFParams:
    """Model-free expert: tabular Q-learning (paper, eq. 4)."""

    alpha: float = 0.6
    """Learning rate alpha."""
    gamma: float = 0.9
    """Discount gamma."""
    tau: float = 0.02
    """Softmax temperature tau of the decision (eq. 3)."""
    q_init: float = 1.0
    """Initial Q of every (s, a), so that untried actions attract exploration."""
    reward_scale: float = 1.0
    """Factor on the reward in the update (public code: 1.9, a robot fault it mimicked)."""
    goal_memory: GoalMemory = "latest"
    """How the rewarded state is remembered (see :data:`GoalMemory`)."""

    def __post_init__(self) -> None:
        _check_choices(self)
        # MC-Rel and MC-VOI recover the RPE as the change of Q over alpha
        _require(0.0 < self.alpha <= 1.0, "alpha", self.alpha, "a learning rate in (0, 1]")
        _require(0.0 <= self.gamma <= 1.0, "gamma", self.gamma, "a discount in [0, 1]")
        _positive("tau", self.tau, "the softmax divides by it")
        _finite("q_init", self.q_init)
        _finite("reward_scale", self.reward_scale)


@dataclass(frozen=True)
class MBParams:
    """Model-based expert: sliding-window transition model, reward model, value iteration."""

    gamma: float = 0.95
    """Discount gamma of value iteration (eq. 2)."""
    tau: float = 0.02
    """Softmax temperature tau of the decision (eq. 3)."""
    q_init: float = 1.0
    """Initial Q of every (s, a); untried pairs keep it (optimism spreads through the max)."""
    window: int = 6
    """N: the transition model keeps the last N outcomes of each (s, a) (eq. 1)."""
    window_kind: Literal["outcomes", "binary-history"] = "outcomes"
    """"outcomes": the last N next states (paper); "binary-history": one N-bit history per
    observed next state (public code)."""
    threshold: float = 0.01
    """Value iteration stops when the summed |dQ| of a sweep falls under this."""
    max_sweeps: int | None = 1000
    """Cap on the sweeps of one inference (None: no cap, the public code)."""
    sweep: Literal["synchronous", "in-place"] = "synchronous"
    """"synchronous": each sweep reads the previous sweep's values (paper); "in-place":
    Gauss-Seidel, each backup sees the values already updated in the sweep (public code)."""
    reward_model: Literal["arrival", "paid-pairs"] = "arrival"
    """"arrival": R(s, a) = sum_s' T(s, a, s') r(s'), r(s') the latest reward on arriving in s'
    (paper); "paid-pairs": only pairs that produced a paid arrival are credited (public code)."""
    reward_scale: float = 1.0
    """Factor on the reward in the reward model (public code: 1.9)."""
    goal_memory: GoalMemory = "latest"
    """How the rewarded state is remembered (see :data:`GoalMemory`)."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _require(0.0 <= self.gamma < 1.0, "gamma", self.gamma, "a discount in [0, 1)")
        _positive("tau", self.tau, "the softmax divides by it")
        _require(self.window >= 1, "window", self.window, "at least 1 outcome")
        _require(
            self.max_sweeps is None or self.max_sweeps >= 1,
            "max_sweeps",
            self.max_sweeps,
            "None or at least 1",
        )
        # without a cap on the sweeps, only the threshold ends a value iteration
        floor = 0.0 if self.max_sweeps is None else -math.inf
        _require(
            floor < self.threshold < math.inf,
            "threshold",
            self.threshold,
            "a finite number, positive when max_sweeps is None",
        )
        _finite("q_init", self.q_init)
        _finite("reward_scale", self.reward_scale)


@dataclass(frozen=True)
class MCParams:
    """Meta-controller: filtered monitoring data, expert values, selection (paper, sec. 2.2.3)."""

    alpha: float = 0.6
    """Low-pass filter rate of the action probabilities and inference times (eq. 5)."""
    eta: float = 7.0
    """kappa = exp(-eta H(s, MF)) weights the time term (eq. 7)."""
    tau: float = 0.02
    """Softmax temperature of the selection (paper)."""
    selection: Literal["softmax", "argmax"] = "softmax"
    """"softmax" over the expert values (paper) or "argmax", exact ties at random (public)."""
    scaled: bool = True
    """Scale H by log2 |A| and T by the larger expert time in the state before adding them (the
    public code does; the paper's text does not say; False gives eq. 7 unscaled)."""
    refresh: Literal["selected", "every-step"] = "selected"
    """Filtered probabilities updated for the selected expert after its inference (paper), or
    for every expert at every step from its current Q, before the selection (public code)."""
    first_visit_both: bool = False
    """On a state's first visit every expert the criterion can choose runs its inference
    (public code; a single-expert agent runs its own alone)."""
    entropy_floor: float = 0.0
    """Probabilities under this are raised to it in the entropy (public code: 1e-7)."""
    clock_ns: int = 1
    """Resolution of the clock whose readings the MC filters, under the wall cost model (public
    code: 1 us; the cost_ns column keeps the nanoseconds)."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _rate("alpha", self.alpha)
        # kappa = exp(-eta H), H >= 0: a weight in (0, 1] for eta >= 0; a negative eta makes it
        # grow with MF's entropy (and overflow), an infinite one gives -inf * 0 at H = 0
        _require(0.0 <= self.eta < math.inf, "eta", self.eta, "a finite number >= 0")
        _positive("tau", self.tau, "the selection's softmax divides by it")
        _require(
            0.0 <= self.entropy_floor < 1.0,
            "entropy_floor",
            self.entropy_floor,
            "a probability in [0, 1)",
        )
        _require(self.clock_ns >= 1, "clock_ns", self.clock_ns, "at least 1 ns")


@dataclass(frozen=True)
class RunRules:
    """How a run starts and how the world behaves around resets and changes."""

    start_state: int | None = None
    """None: the first state is drawn among the initial states (paper); public code: 0."""
    start_visited: bool = False
    """The start state counts as already visited by the MC (public code)."""
    phantom_transition: bool = False
    """Before anything else both experts learn (0, 0, 0, reward 0) (public code)."""
    reset_on: Literal["paid", "rewarded-state"] = "paid"
    """"paid": the action after a paid arrival resets, and is not learned (paper);
    "rewarded-state": acting from the world's current rewarded state resets, and the experts
    alone decide whether to learn it (public code)."""
    discard_reward_at_move: bool = False
    """The reward of the first action after the reward moves is discarded (public code)."""

    def __post_init__(self) -> None:
        _check_choices(self)


@dataclass(frozen=True)
class ReliabilityParams:
    """MC-Rel: reliability-based arbitration (Lee, Shimojo & O'Doherty 2014;
    metanav.agents.arbiters).

    Not Lee et al.'s fitted values (fitted to people on a two-stage task, they do not transfer):
    defaults chosen so that P(MB) rises within a few steps of unreliable MF and falls within a
    few tens once both are reliable; a sweep moves them.
    """

    rpe_rate: float = 0.2
    """Rate of the filter on MF's absolute reward prediction error (Pearce-Hall-like)."""
    spe_rate: float = 0.2
    """Rate of the filter on MB's state prediction error, 1 - T(s, a, s')."""
    rpe_max: float = 1.0
    """The absolute RPE taken as fully unreliable: chi_MF = 1 - min(filtered |RPE| / this, 1)."""
    mf_to_mb_a: float = 1.0
    """A of the MF -> MB rate alpha(chi_MF) = A / (1 + exp(B chi_MF))."""
    mf_to_mb_b: float = 5.0
    """B of the MF -> MB rate."""
    mb_to_mf_a: float = 1.0
    """A of the MB -> MF rate beta(chi_MB) = A / (1 + exp(B chi_MB))."""
    mb_to_mf_b: float = 5.0
    """B of the MB -> MF rate (positive: an unreliable MB hands over to MF, as in Lee et al.)."""
    p_mb_start: float = 0.5
    """P(MB) at the start of a run."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _rate("rpe_rate", self.rpe_rate)
        _rate("spe_rate", self.spe_rate)
        _positive("rpe_max", self.rpe_max, "chi_MF divides the filtered |RPE| by it")
        for name in ("mf_to_mb", "mb_to_mf"):
            a, b = getattr(self, f"{name}_a"), getattr(self, f"{name}_b")
            _require(0.0 <= a < math.inf, f"{name}_a", a, "a finite rate >= 0")
            # exp(B chi) with chi in [0, 1]
            _require(
                abs(b) <= EXP_LIMIT,
                f"{name}_b",
                b,
                f"between -{EXP_LIMIT:.2f} and {EXP_LIMIT:.2f} (exp(B chi) overflows past it)",
            )
        _require(0.0 <= self.p_mb_start <= 1.0, "p_mb_start", self.p_mb_start, "in [0, 1]")


@dataclass(frozen=True)
class VOIParams:
    """MC-VOI: value of information against the cost of deliberation (Keramati et al. 2011)."""

    prior_sd: float = 0.5
    """Standard deviation of MF's Q estimate of a pair before its first RPE."""
    variance_rate: float = 0.2
    """Rate of the filter on squared RPEs that estimates MF's uncertainty per (s, a)."""
    reward_rate: float = 0.05
    """Rate of the filter on rewards that estimates the average reward per step, R-bar."""
    price: float = 1.0
    """Steps of reward lost per unit of scaled deliberation time: cost = price R-bar T_MB."""

    def __post_init__(self) -> None:
        _check_choices(self)
        # its square is the prior variance, which must be a finite float
        limit = math.sqrt(sys.float_info.max)
        _require(
            0.0 <= self.prior_sd <= limit,
            "prior_sd",
            self.prior_sd,
            f"a standard deviation in [0, {limit:.3g}] (its square is the prior variance)",
        )
        _rate("variance_rate", self.variance_rate)
        _rate("reward_rate", self.reward_rate)
        # price * R-bar * T: an infinite price gives inf * 0 before the first reward
        _require(0.0 <= self.price < math.inf, "price", self.price, "a finite number >= 0")


@dataclass(frozen=True)
class GateParams:
    """MC-Gate: MB only while MF's current policy entropy is high, with hysteresis."""

    on_bits: float = 1.0
    """MB takes a state over when H(MF's policy there) rises above this (bits)."""
    off_bits: float = 0.5
    """MF takes it back when that entropy falls under this (bits; at most ``on_bits``)."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _require(0.0 <= self.on_bits < math.inf, "on_bits", self.on_bits, "a finite entropy >= 0")
        if not 0.0 <= self.off_bits <= self.on_bits:
            msg = (
                f"off_bits={self.off_bits!r} must lie between 0 and on_bits={self.on_bits!r} "
                "(MF takes a state back at a lower entropy than MB takes it over)"
            )
            raise AgentOptionError("off_bits", msg)


@dataclass(frozen=True)
class Preset:
    """Everything a preset switches, for every part of a run."""

    name: str
    mf: MFParams = field(default_factory=MFParams)
    mb: MBParams = field(default_factory=MBParams)
    mc: MCParams = field(default_factory=MCParams)
    run: RunRules = field(default_factory=RunRules)
    reliability: ReliabilityParams = field(default_factory=ReliabilityParams)
    voi: VOIParams = field(default_factory=VOIParams)
    gate: GateParams = field(default_factory=GateParams)


PAPER = Preset("paper")

PUBLIC_CODE = Preset(
    "public-code",
    mf=MFParams(reward_scale=1.9, goal_memory="single"),
    mb=MBParams(
        gamma=0.9,
        window=10,
        window_kind="binary-history",
        max_sweeps=None,
        sweep="in-place",
        reward_model="paid-pairs",
        reward_scale=1.9,
        goal_memory="single",
    ),
    mc=MCParams(
        selection="argmax",
        refresh="every-step",
        first_visit_both=True,
        entropy_floor=1e-7,
        clock_ns=1000,
    ),
    run=RunRules(
        start_state=0,
        start_visited=True,
        phantom_transition=True,
        reset_on="rewarded-state",
        discard_reward_at_move=True,
    ),
)

#: The presets by name; ``paper`` is the default everywhere.
PRESETS: dict[str, Preset] = {p.name: p for p in (PAPER, PUBLIC_CODE)}


def preset(name: str, **overrides: object) -> Preset:
    """The preset called ``name``; ``overrides`` replace whole parts (``mc=MCParams(...)``)."""
    try:
        chosen = PRESETS[name]
    except KeyError:
        msg = f"preset={name!r} must be one of {', '.join(PRESETS)}"
        raise AgentOptionError("preset", msg) from None
    parts = {f.name: f.type for f in fields(Preset)}
    for part, value in overrides.items():
        if part not in parts or part == "name":
            known = ", ".join(p for p in parts if p != "name")
            msg = f"{part}= is not a part of a preset; its parts are {known}"
            raise AgentOptionError(part, msg)
        wanted = type(getattr(chosen, part))
        if not isinstance(value, wanted):
            msg = f"{part}={value!r} must be a {wanted.__name__}"
            raise AgentOptionError(part, msg)
    return replace(chosen, **overrides) if overrides else chosen  # type: ignore[arg-type]
