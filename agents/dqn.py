"""The DQN baseline: a deep Q-network over the one-hot state, with experience replay.

Dromnelle et al. (2020), section 4.1, compare their architecture with "a reference learning
algorithm in the literature, a DQN" (Mnih et al. 2015, *Nature* 518: 529–533): "two hidden layers
of 76 neurons which takes as input a vector of size 38 (... 1 if the state is active, and 0 if
not), returns a vector of size 8 (... the 8 action-values of the active state) and uses
experience replay. Its parameters are alpha = 0.1, gamma = 0.95 and tau = 0.05." Those are the
defaults of :class:`DQNParams`; the network is sized by the table (S inputs, A outputs).

The algorithm (Mnih et al. 2015, Algorithm 1), one executed transition at a time:

1. *learning* — store (s, a, r, s', done) in a replay buffer; once it holds ``learning_starts``
   transitions, take one gradient step per executed action on a minibatch drawn uniformly (with
   replacement) from it, towards y = r + gamma (1 - done) max_a' Q_target(s', a'); every
   ``target_sync`` gradient steps the target network is set to the online one;
2. *inference* — the forward pass of the online network for the current state (the inference
   cost the run loop measures; ``ops`` = its multiply-accumulates, :attr:`QNetwork.macs`);
3. *decision* — softmax over those values, P(a|s) ∝ exp(Q(s, a) / tau) (eq. 3, as the tabular
   experts; tau = 0.05).

Choices where the paper is silent (each a field of :class:`DQNParams`):

- Optimiser: plain SGD, learning rate 0.1 (``torch.optim.SGD``; Adam is ``torch.optim.Adam``).
  Building the first of them imports ``torch._dynamo``, 1.3-1.7 s once per process, against
  ~35 s of training per run: paid once per worker, so it is torch's own. The paper's
  alpha = 0.1 is a learning rate; the public implementation passed it to Adam, but Adam's steps
  are about lr per weight whatever the gradient, so 0.1 moves each weight by up to 0.1 per
  minibatch, two orders above Adam's usual 1e-3; for SGD on targets in [0, 1], 0.1 is an
  ordinary rate. Measured on the real arena (6400 actions,
  goal moved at 1600, 3 runs each, a quick harness): SGD at 0.1 earned 46 rewards, Adam at 0.1
  30, Adam at 1e-3 144 — against 34 expected of a uniformly random policy and 212 of the softmax
  (tau = 0.05) over the exact optimal values (computed from the tables). The paper's rate leaves
  the DQN close to random, whichever optimiser; the agent "DQN-Adam" (:data:`ADAM`) is the DQN
  with Adam at 1e-3, the one a user would reach for, run beside it so that the comparison does not
  rest on one learning rate. ``optimizer="adam"`` with the default rate is the public code's.
- Loss: Huber (smooth L1, delta = 1) of the TD error, Mnih et al.'s error clipping; with rewards
  in [0, 1] most errors are under 1, where it is half the squared error.
- Replay: 1000 transitions (as the public implementation), first in first out, so that after a
  change the stale experience is gone within 1000 actions; minibatch 32 (Mnih et al.); training
  starts once 32 transitions are stored (the public code also waited for the first reward: not
  done here, the zero-reward transitions are experience too), one gradient step per action.
- Target network: yes (Mnih et al.), synchronised every 50 gradient steps (0 disables it).
- Terminal transitions: an arrival that pays r > 0 ends an episode (done = 1: y = r), and the
  reset action out of a state whose latest arrival paid is not learned — the tabular experts'
  "its Q values are 0 and the transition out of it is not learned" (SPEC, "The experts").
- Initialisation: PyTorch's default for linear layers, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for
  weights and biases, drawn from the run's own generator. Unlike the tabular experts' Q = 1 there
  is no optimistic start: values start near 0 and exploration is the softmax's.
- Determinism: every draw (initialisation, minibatch indices) comes from one
  ``torch.Generator`` seeded from the run's seed; the softmax decision uses the run loop's numpy
  generator, like every expert. ``torch.set_num_threads(1)`` (process-wide) on construction, so
  that replications run in parallel processes do not fight over cores; single-threaded CPU kernels
  also make a run repeatable bit for bit.

Deviations from the paper: none in what it states ("DQN-Adam" deviates in its learning rate,
1e-3 for 0.1, and says so in its name). The same DQN runs under both presets. From the public
implementation (v1, the 76-unit network): SGD instead of Adam, minibatch 32 instead of 128, target
sync every 50 gradient steps instead of every 20 actions, training from the 32nd transition
instead of after the first reward, Huber instead of squared loss, and a fixed tau (it annealed its
inverse temperature and learning rate after the first reward).

Costs: the inference is the forward pass alone (the softmax is not inside it); its ``ops`` count is
the forward pass's multiply-accumulates for one state, H * H + A * H (6384 for 76 units and 8
actions; the first layer of a one-hot input is a read, counted 0). The training steps run inside
:meth:`DQNExpert.learn`, which the run loop times as ``learn_ns``, apart from the inference.

Implementation notes (speed: a 6400-action run in a few seconds on one core): the first layer of a
one-hot input is a column of its weight, so it is read by index (the same values and gradients as
the product with the one-hot vector, without building it); the replay buffer is preallocated numpy
arrays seen by torch without copies; the forward pass of inference runs under
``torch.inference_mode`` on 1-D tensors.

torch is an optional dependency (``pip install 'metanav[dqn]'``): this module imports without it,
and building a :class:`DQNExpert` without it raises :class:`TorchMissingError`.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from metanav.agents.base import (
    AgentSetup,
    Decision,
    Inference,
    RewardedStates,
    Transition,
    draw,
    softmax,
)
from metanav.agents.criteria import SingleExpert
from metanav.agents.errors import AgentOptionError

if TYPE_CHECKING:
    from types import ModuleType

    import torch
    from numpy.typing import NDArray

    from metanav.agents.params import Preset

__all__ = [
    "ADAM",
    "DQNExpert",
    "DQNParams",
    "QNetwork",
    "ReplayBuffer",
    "TorchMissingError",
    "dqn_adam_agent",
    "dqn_agent",
    "import_torch",
]

#: The one command that installs the CPU build of torch pinned in pyproject.toml.
INSTALL_HINT = "pip install 'metanav[dqn]' (or: pip install torch==2.13.0)"


class TorchMissingError(ImportError):
    """The DQN was asked for, but torch (the ``dqn`` extra) is not installed."""


def import_torch() -> ModuleType:
    """torch, imported on first use; without it a one-line error that says how to install it."""
    try:
        return importlib.import_module("torch")
    except ImportError as err:
        msg = f"the DQN agent needs PyTorch, which is not installed ({err}); {INSTALL_HINT}"
        raise TorchMissingError(msg) from err


@dataclass(frozen=True)
class DQNParams:
    """The DQN baseline (paper, section 4.1; defaults: the paper's, or the choices above)."""

    hidden: int = 76
    """Units in each of the two hidden layers (ReLU)."""
    learning_rate: float = 0.1
    """The paper's alpha: the optimiser's learning rate."""
    gamma: float = 0.95
    """Discount gamma of the TD target."""
    tau: float = 0.05
    """Softmax temperature tau of the decision (eq. 3)."""
    optimizer: Literal["sgd", "adam"] = "sgd"
    """"sgd": plain stochastic gradient descent; "adam": as the public implementation."""
    replay_capacity: int = 1000
    """Transitions kept in the replay buffer (the oldest is overwritten)."""
    batch_size: int = 32
    """Transitions per minibatch, drawn uniformly with replacement."""
    learning_starts: int = 32
    """Stored transitions needed before the first gradient step."""
    train_every: int = 1
    """One gradient step every this many learned transitions."""
    target_sync: int = 50
    """Gradient steps between copies of the online network into the target (0: no target)."""

    def __post_init__(self) -> None:
        for name in ("hidden", "replay_capacity", "batch_size", "train_every"):
            if getattr(self, name) < 1:
                msg = f"DQN parameter {name} must be >= 1, got {getattr(self, name)!r}"
                raise AgentOptionError(name, msg)
        if self.learning_starts > self.replay_capacity:
            msg = (
                f"DQN learning_starts {self.learning_starts!r} exceeds replay_capacity "
                f"{self.replay_capacity!r}; training would never start"
            )
            raise AgentOptionError("learning_starts", msg)


class QNetwork:
    """one-hot(S) -> Linear(S, H) -> ReLU -> Linear(H, H) -> ReLU -> Linear(H, A).

    Weights in PyTorch's ``nn.Linear`` layout (out, in). The forward passes take state indices:
    the first layer's output for state s is column s of its weight plus its bias, which is what
    the product with the one-hot vector computes (:meth:`forward_dense` does that product, for
    the tests).
    """

    def __init__(
        self, n_states: int, n_actions: int, hidden: int, generator: torch.Generator
    ) -> None:
        th = import_torch()
        shapes = [(hidden, n_states), (hidden, hidden), (n_actions, hidden)]
        self.parameters: list[torch.Tensor] = []
        for fan_out, fan_in in shapes:
            bound = fan_in**-0.5  # nn.Linear's default initialisation
            for shape in ((fan_out, fan_in), (fan_out,)):
                tensor = th.empty(shape).uniform_(-bound, bound, generator=generator)
                self.parameters.append(tensor.requires_grad_())
        self.w1, self.b1, self.w2, self.b2, self.w3, self.b3 = self.parameters
        # w1 transposed and contiguous would make the row read cheaper, but it must stay the
        # optimised parameter itself: the column read below is a strided view, no copy.

    @property
    def macs(self) -> int:
        """Multiply-accumulates of one forward pass for one state (the first layer is a read)."""
        hidden, n_actions = self.w2.shape[0], self.w3.shape[0]
        return hidden * hidden + n_actions * hidden

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """Q values, shape (B, A), of a batch of state indices, shape (B,)."""
        hidden = (self.w1.t()[states] + self.b1).relu()
        hidden = (hidden @ self.w2.t() + self.b2).relu()
        return hidden @ self.w3.t() + self.b3

    def forward_dense(self, one_hot: torch.Tensor) -> torch.Tensor:
        """Q values, shape (B, A), of a batch of input vectors, shape (B, S)."""
        hidden = (one_hot @ self.w1.t() + self.b1).relu()
        hidden = (hidden @ self.w2.t() + self.b2).relu()
        return hidden @ self.w3.t() + self.b3

    def values(self, state: int) -> torch.Tensor:
        """Q values, shape (A,), of one state: the inference's forward pass (1-D, no batch)."""
        hidden = (self.w1[:, state] + self.b1).relu_()
        hidden = self.b2.addmv(self.w2, hidden).relu_()
        return self.b3.addmv(self.w3, hidden)

    def load(self, other: QNetwork) -> None:
        """Copy ``other``'s weights into this network (the target network's synchronisation)."""
        th = import_torch()
        with th.no_grad():
            for mine, theirs in zip(self.parameters, other.parameters, strict=True):
                mine.copy_(theirs)


class ReplayBuffer:
    """A first-in-first-out store of transitions, preallocated, seen by torch without copies."""

    def __init__(self, capacity: int) -> None:
        th = import_torch()
        self.capacity = capacity
        self.size = 0
        self._next = 0
        self._state = np.zeros(capacity, dtype=np.int64)
        self._action = np.zeros(capacity, dtype=np.int64)
        self._reward = np.zeros(capacity, dtype=np.float32)
        self._next_state = np.zeros(capacity, dtype=np.int64)
        self._not_done = np.zeros(capacity, dtype=np.float32)
        # Views on the same memory: what add() writes through numpy, sample() reads through torch.
        self.tensors: tuple[torch.Tensor, ...] = tuple(
            th.from_numpy(column)
            for column in (
                self._state,
                self._action,
                self._reward,
                self._next_state,
                self._not_done,
            )
        )

    def add(self, state: int, action: int, reward: float, next_state: int, done: bool) -> None:
        """Store one transition, overwriting the oldest when full."""
        i = self._next
        self._state[i] = state
        self._action[i] = action
        self._reward[i] = reward
        self._next_state[i] = next_state
        self._not_done[i] = 0.0 if done else 1.0
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
        """(states, actions, rewards, next states, 1 - done) of a uniform draw with replacement."""
        th = import_torch()
        index = th.randint(0, self.size, (batch_size,), generator=generator)
        return tuple(column[index] for column in self.tensors)


class DQNExpert:
    """The DQN baseline as an expert of the decision layer (see the module docstring).

    ``seed`` seeds the torch generator of the initialisation and the minibatch draws; the run
    loop calls :meth:`seed` with a stream of the run's own seed before the run starts. After
    each :meth:`learn`, :attr:`train_ns` holds the time of the gradient step it ran (0 if none);
    :attr:`train_steps` and :attr:`train_ns_total` are the run's totals. The run loop times the
    whole of :meth:`learn` as the step's ``learn_ns``: the DQN's learning, the bulk of its
    compute, is reported apart from its inference.
    """

    name = "DQN"

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        params: DQNParams | None = None,
        *,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        self.params = params if params is not None else DQNParams()
        self.n_states, self.n_actions = n_states, n_actions
        self.seed(seed)

    def seed(self, seed: int | np.random.SeedSequence) -> None:
        """Start afresh from ``seed``: new weights, an empty replay buffer, nothing learned."""
        th = import_torch()
        th.set_num_threads(1)
        if isinstance(seed, np.random.SeedSequence):
            seed = int(seed.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
        self.generator = th.Generator().manual_seed(seed)
        p, n_states, n_actions = self.params, self.n_states, self.n_actions
        self.online = QNetwork(n_states, n_actions, p.hidden, self.generator)
        self.target = QNetwork(n_states, n_actions, p.hidden, self.generator)
        self.target.load(self.online)
        # torch's optimisers: no momentum, no weight decay; Adam with torch's defaults
        chosen = th.optim.SGD if p.optimizer == "sgd" else th.optim.Adam
        self.optimizer: torch.optim.Optimizer = chosen(self.online.parameters, lr=p.learning_rate)
        self.replay = ReplayBuffer(p.replay_capacity)
        # The values of the latest inference in each state: what policy() reads.
        self._values = np.zeros((n_states, n_actions), dtype=np.float64)
        # A state is rewarded while its latest arrival paid: acting from it is the reset.
        self.goals = RewardedStates(n_states, "latest")
        self._learned = 0
        self.train_steps = 0
        self.train_ns = 0
        self.train_ns_total = 0
        self.last_loss = float("nan")

    # -- learning ------------------------------------------------------------------------------

    def learn(self, transition: Transition) -> None:
        """Store the transition and, when due, take one gradient step (timed: :attr:`train_ns`)."""
        s, a, s_next, r = transition
        self.train_ns = 0
        if s in self.goals:
            return  # the reset out of the rewarded state is the world's doing, not learned
        self.goals.observe(s_next, r)
        self.replay.add(s, a, r, s_next, done=r > 0)
        self._learned += 1
        p = self.params
        if self.replay.size >= p.learning_starts and self._learned % p.train_every == 0:
            start = time.perf_counter_ns()
            self.last_loss = self.train_step()
            self.train_ns = time.perf_counter_ns() - start
            self.train_ns_total += self.train_ns

    def train_step(self) -> float:
        """One gradient step on a minibatch from the replay buffer; the loss before the step."""
        batch = self.replay.sample(self.params.batch_size, self.generator)
        loss = self.td_loss(batch)
        self.optimizer.zero_grad()
        import_torch().autograd.backward(loss)
        self.optimizer.step()
        self.train_steps += 1
        sync = self.params.target_sync
        if sync > 0 and self.train_steps % sync == 0:
            self.target.load(self.online)
        return float(loss.detach())

    def td_loss(self, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Huber loss of Q(s, a) against y = r + gamma (1 - done) max_a' Q_target(s', a')."""
        th = import_torch()
        states, actions, rewards, next_states, not_done = batch
        bootstrap = self.target if self.params.target_sync > 0 else self.online
        with th.no_grad():
            best_next = bootstrap.forward(next_states).amax(dim=1)
            targets = rewards.addcmul(not_done, best_next, value=self.params.gamma)
        predicted = self.online.forward(states).gather(1, actions.unsqueeze(1)).squeeze(1)
        loss: torch.Tensor = th.nn.functional.smooth_l1_loss(predicted, targets)
        return loss

    # -- inference and decision ----------------------------------------------------------------

    def infer(self, state: int) -> Inference:
        """The online network's forward pass for ``state``; ops = its multiply-accumulates."""
        th = import_torch()
        with th.inference_mode():
            values = self.online.values(state).numpy().astype(np.float64)
        self._values[state] = values
        return Inference(values, self.online.macs)

    def policy(self, state: int) -> NDArray[np.float64]:
        """Softmax over the values of the latest inference in ``state`` (uniform before any)."""
        return softmax(self._values[state], self.params.tau)

    def decide(self, state: int, rng: np.random.Generator) -> Decision:
        """Draw an action from :meth:`policy` with the run's generator."""
        probabilities = self.policy(state)
        return Decision(draw(probabilities, rng), probabilities)


#: The DQN as most users would configure it: Adam at its usual rate 1e-3 (Kingma & Ba 2015)
#: instead of the paper's 0.1; everything else as :class:`DQNParams`.
ADAM = DQNParams(optimizer="adam", learning_rate=1e-3)


def dqn_agent(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """The paper's DQN baseline alone (the run loop's agent "DQN"); the same in every preset."""
    return AgentSetup((DQNExpert(n_states, n_actions, DQNParams()),), SingleExpert(0, "DQN"))


def dqn_adam_agent(n_states: int, n_actions: int, preset: Preset) -> AgentSetup:
    """The DQN with Adam at 1e-3 (the run loop's agent "DQN-Adam"), see :data:`ADAM`."""
    return AgentSetup((DQNExpert(n_states, n_actions, ADAM),), SingleExpert(0, "DQN"))
