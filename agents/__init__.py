"""The experts (model-free, model-based, DQN), the arbitration criteria and the meta-controller.

This package depends on nothing else in metanav: it sees integer states, actions and rewards.
"""

from __future__ import annotations

__all__: list[str] = []
