"""The parameter records refuse, when built, values outside their meaningful domain and Literal
fields outside their choices, so that neither engine (the Python reference, the compiled
kernel) ever runs on them: before, rpe_max=0 or an overflowing exp raised in the reference and
gave inf/NaN in the kernel."""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from metanav.agents.arbiters import Reliability
from metanav.agents.base import Transition
from metanav.agents.errors import AgentOptionError
from metanav.agents.params import (
    EXP_LIMIT,
    PRESETS,
    GateParams,
    MBParams,
    MCParams,
    MFParams,
    ReliabilityParams,
    RunRules,
    VOIParams,
    field_choices,
    preset,
)
from metanav.agents.registry import check_agents
from metanav.core.errors import MetanavError, OptionError


@pytest.mark.parametrize(
    ("record", "field", "value", "says"),
    [
        (ReliabilityParams, "rpe_max", 0.0, "rpe_max=0.0 must be a positive finite number"),
        (ReliabilityParams, "rpe_max", math.inf, "rpe_max=inf must be a positive finite"),
        (ReliabilityParams, "rpe_rate", 1.5, "rpe_rate=1.5 must be a filter rate between 0 and 1"),
        (ReliabilityParams, "spe_rate", -0.1, "spe_rate=-0.1 must be a filter rate"),
        (ReliabilityParams, "mf_to_mb_b", 710.0, "mf_to_mb_b=710.0 must be between -709.78 and"),
        (ReliabilityParams, "mb_to_mf_b", -1e3, "mb_to_mf_b=-1000.0 must be between -709.78"),
        (ReliabilityParams, "mb_to_mf_a", -1.0, "mb_to_mf_a=-1.0 must be a finite rate >= 0"),
        (ReliabilityParams, "p_mb_start", 1.5, "p_mb_start=1.5 must be in [0, 1]"),
        (
            VOIParams,
            "prior_sd",
            1e155,
            "prior_sd=1e+155 must be a standard deviation in [0, 1.34e+154]",
        ),
        (VOIParams, "prior_sd", -0.5, "prior_sd=-0.5 must be a standard deviation"),
        (VOIParams, "variance_rate", 2.0, "variance_rate=2.0 must be a filter rate"),
        (VOIParams, "reward_rate", math.nan, "reward_rate=nan must be a filter rate"),
        (VOIParams, "price", math.inf, "price=inf must be a finite number >= 0"),
        (VOIParams, "price", -1.0, "price=-1.0 must be a finite number >= 0"),
        (GateParams, "on_bits", math.inf, "on_bits=inf must be a finite entropy >= 0"),
        (GateParams, "off_bits", 2.0, "off_bits=2.0 must lie between 0 and on_bits=1.0"),
        (MCParams, "eta", -1.0, "eta=-1.0 must be a finite number >= 0"),
        (MCParams, "eta", math.inf, "eta=inf must be a finite number >= 0"),
        (MCParams, "tau", 0.0, "tau=0.0 must be a positive finite number"),
        (MCParams, "alpha", 1.2, "alpha=1.2 must be a filter rate between 0 and 1"),
        (MCParams, "entropy_floor", 1.0, "entropy_floor=1.0 must be a probability in [0, 1)"),
        (MCParams, "clock_ns", 0, "clock_ns=0 must be at least 1 ns"),
        (MFParams, "alpha", 0.0, "alpha=0.0 must be a learning rate in (0, 1]"),
        (MFParams, "tau", -0.02, "tau=-0.02 must be a positive finite number"),
        (MFParams, "q_init", math.inf, "q_init=inf must be a finite number"),
        (MBParams, "gamma", 1.0, "gamma=1.0 must be a discount in [0, 1)"),
        (MBParams, "window", 0, "window=0 must be at least 1 outcome"),
        (MBParams, "max_sweeps", 0, "max_sweeps=0 must be None or at least 1"),
    ],
)
def test_a_value_outside_its_domain_is_refused_when_built(
    record: type, field: str, value: object, says: str
) -> None:
    with pytest.raises(ValueError, match=f"^{re.escape(says)}"):
        record(**{field: value})


def test_without_a_cap_on_sweeps_the_threshold_must_end_value_iteration() -> None:
    assert MBParams(threshold=0.0).threshold == 0.0  # max_sweeps=1000 ends it
    with pytest.raises(ValueError, match=r"threshold=0.0 must be a finite number, positive when"):
        MBParams(max_sweeps=None, threshold=0.0)


@pytest.mark.parametrize(
    ("record", "field", "value", "choices"),
    [
        (MCParams, "selection", "bogus", "'softmax', 'argmax'"),
        (MCParams, "refresh", "always", "'selected', 'every-step'"),
        (MBParams, "window_kind", "ring", "'outcomes', 'binary-history'"),
        (MBParams, "sweep", "async", "'synchronous', 'in-place'"),
        (MBParams, "reward_model", "x", "'arrival', 'paid-pairs'"),
        (MFParams, "goal_memory", "all", "'latest', 'single'"),
        (RunRules, "reset_on", "never", "'paid', 'rewarded-state'"),
    ],
)
def test_a_literal_field_outside_its_choices_is_refused(
    record: type, field: str, value: str, choices: str
) -> None:
    with pytest.raises(ValueError, match=f"^{field}='{value}' must be one of {choices}$"):
        record(**{field: value})


def test_the_choices_are_read_from_the_annotations() -> None:
    assert field_choices(MCParams) == {
        "selection": ("softmax", "argmax"),
        "refresh": ("selected", "every-step"),
    }
    assert field_choices(GateParams) == {}


def test_both_presets_and_the_edges_of_each_domain_are_accepted() -> None:
    for rules in PRESETS.values():  # built at import: every shipped value is in its domain
        assert replace(rules.mc) == rules.mc
    ReliabilityParams(rpe_rate=0.0, spe_rate=1.0, mf_to_mb_a=0.0, p_mb_start=1.0)
    VOIParams(prior_sd=0.0, variance_rate=0.0, reward_rate=1.0, price=0.0)
    GateParams(on_bits=0.0, off_bits=0.0)
    MCParams(eta=0.0, alpha=1.0, entropy_floor=0.0)


def test_the_exp_bound_is_where_the_reference_would_overflow() -> None:
    """B at the bound: exp(B chi) for chi = 1 is the largest finite float's order, and the
    Python reference runs; just past it CPython's exp raises, which is what the bound refuses."""
    assert math.isfinite(math.exp(EXP_LIMIT))
    with pytest.raises(OverflowError):
        math.exp(math.nextafter(EXP_LIMIT, math.inf) + 1e-9)
    params = ReliabilityParams(mf_to_mb_b=EXP_LIMIT, mb_to_mf_b=-EXP_LIMIT)
    criterion = Reliability(params, tau=0.02)
    criterion.observe(Transition(0, 0, 0, 0.0), 0.0, 0.0)  # chi_MF = chi_MB = 1
    # alpha = 1 / (1 + exp(709.78)) ~ 0 (no MF -> MB), beta = 1 / (1 + exp(-709.78)) = 1
    assert criterion.p_mb == 0.0
    limit = math.sqrt(sys.float_info.max)
    assert np.isfinite(np.full(1, VOIParams(prior_sd=limit).prior_sd ** 2)).all()


@pytest.mark.parametrize(
    ("refuse", "argument", "message"),
    [
        (lambda: MFParams(alpha=1.5), "alpha", "alpha=1.5 must be a learning rate in (0, 1]"),
        (lambda: preset("nope"), "preset", "preset='nope' must be one of paper, public-code"),
        (lambda: check_agents("MB,MB"), "agents", "agents='MB,MB' lists an agent twice"),
        (lambda: check_agents("MB,XYZ"), "agents", "agents='MB,XYZ': "),
        (lambda: MFParams(alpha="0.5"), "alpha", "alpha='0.5' must be a number"),  # type: ignore[arg-type]
        (lambda: preset("paper", nope=1), "nope", "nope= is not a part of a preset; its parts"),
        (lambda: preset("paper", mf=1), "mf", "mf=1 must be a MFParams"),
    ],
)
def test_the_agents_refuse_with_the_projects_option_error(
    refuse: Callable[[], object], argument: str, message: str
) -> None:
    # one line for the command line (a MetanavError), a ValueError for Python users, the argument
    # named as Python names it
    with pytest.raises(AgentOptionError) as caught:
        refuse()
    assert isinstance(caught.value, OptionError)
    assert isinstance(caught.value, MetanavError)
    assert isinstance(caught.value, ValueError)
    assert caught.value.argument == argument
    assert str(caught.value).startswith(message)
    assert "\n" not in str(caught.value)
