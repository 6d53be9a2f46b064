"""Arbitration criteria: the meta-controller's expert values from entropies and inference times.

Dromnelle et al. (2020), "Meta-controller and arbitration method": the quality of learning of an
expert in a state is the entropy H(s, E), in bits, of its filtered action probabilities (eq. 6);
the expert value is ``Q(s, E) = -(H(s, E) + kappa T(s, E))`` with ``kappa = exp(-eta H(s, MF))``,
eta = 7 (eq. 7), T the filtered inference time.

Deviation (SPEC, and the public implementation): by default both terms are scaled to [0, 1]
before they are added — H by log2 |A|, T by the larger of the experts' times in the state (0 when
both are 0) — since unscaled, seconds against bits, the time term hardly counts. ``scaled=False``
gives eq. 7 as printed (T in the run's cost unit: seconds, or backups). kappa always uses H(s, MF)
in bits (the public code's ``-k 7``).

The criteria offered: entropy and cost (MC-EC), entropy only (MC-E), random (MC-Rnd, equal values:
a fair draw among the experts) and a single expert (MF only, MB only, DQN). Each implements
:class:`metanav.agents.base.Criterion`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EntropyAndCost",
    "EntropyOnly",
    "Random",
    "SingleExpert",
    "entropy_bits",
    "kappa",
]

_LN2 = math.log(2.0)


def entropy_bits(probs: NDArray[np.float64], floor: float = 0.0) -> NDArray[np.float64]:
    """Shannon entropy in bits along the last axis (eq. 6), 0 log 0 = 0.

    ``floor > 0`` raises smaller probabilities to it first (the public code uses 1e-7).
    """
    p = np.maximum(probs, floor) if floor > 0.0 else probs
    # no zero (the usual case): two numpy calls fewer, the same values bit for bit
    if p.size and p.min() > 0.0:
        terms = p * np.log(p)
    else:
        positive = p > 0.0
        terms = np.where(positive, p * np.log(np.where(positive, p, 1.0)), 0.0)
    return np.asarray(-terms.sum(axis=-1) / _LN2, dtype=np.float64)


def kappa(h_mf: float, eta: float = 7.0) -> float:
    """kappa = exp(-eta H(s, MF)), H in bits: the weight of the time term (eq. 7)."""
    return math.exp(-eta * h_mf)


class EntropyAndCost:
    """MC-EC: ``Q(s, E) = -(H + kappa T)``, scaled terms by default (eq. 7)."""

    name = "entropy-cost"

    def __init__(
        self, mf_index: int, n_actions: int, *, eta: float = 7.0, scaled: bool = True
    ) -> None:
        self.mf_index, self.eta, self.scaled = mf_index, eta, scaled
        self._h_scale = 1.0 / math.log2(n_actions) if scaled else 1.0

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        # Python floats: on two experts numpy's per-call cost is most of the work
        h, t = entropy.tolist(), time.tolist()
        weight = math.exp(-self.eta * h[self.mf_index])
        if self.scaled:
            longest = max(t)
            t = [x / longest for x in t] if longest > 0.0 else [0.0] * len(t)
        scale = self._h_scale
        return np.array([-(hk * scale + weight * tk) for hk, tk in zip(h, t, strict=True)])


class EntropyOnly:
    """MC-E: ``Q(s, E) = -H(s, E)`` (scaled by log2 |A| like MC-EC's term)."""

    name = "entropy"

    def __init__(self, n_actions: int, *, scaled: bool = True) -> None:
        self._h_scale = 1.0 / math.log2(n_actions) if scaled else 1.0

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return np.asarray(-entropy * self._h_scale)


class Random:
    """MC-Rnd: equal values, so every selection rule draws the experts with equal chance."""

    name = "random"

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return np.zeros_like(entropy)


class SingleExpert:
    """One expert always (MF only, MB only, DQN): the others' values are -inf."""

    def __init__(self, index: int, name: str) -> None:
        self.index = index
        self.name = f"only-{name}"

    def values(
        self, entropy: NDArray[np.float64], time: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        values = np.full(len(entropy), -np.inf)
        values[self.index] = 0.0
        return values
