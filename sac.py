"""Soft Actor-Critic (Haarnoja et al. 2018), CleanRL-style, as a small importable class.

Read top to bottom: the config, the replay buffer, the two networks, the optimiser, the agent
(act / update / state_dict / load).  Imports nothing of this project and knows nothing about ropes:
observations are flat float vectors, actions live in [-1, 1]^act_dim (the environment scales them).

Cheapness on a CPU core is a design goal (the learner competes with the simulator).  Measured
at obs 115 / act 4 / 2x256 / batch 256 on one thread, an update costs well under half of SB3's:
  * the twin critics are one `QEnsemble` module: both Q heads (and both targets) run in one
    batched matmul per layer, with one fused Polyak op;
  * our `Adam` runs torch's fused kernel without `torch.optim`'s per-call bookkeeping (which
    cost as much as the kernel here); the actor's loss runs the critics with their weights
    frozen, so it trains no critic weight and computes no weight gradient there; alpha's gradient
    is written out (its loss is linear in log alpha);
  * on CPUs with AMX, float32 matmuls run as bf16 x bf16 -> fp32 (`bf16_matmul`, ~1.5x);
  * the buffer samples with numpy fancy indexing straight into preallocated float32 arrays;
  * no per-sample Python, no `.item()` inside the gradient step.
Use one torch thread per process on a shared 2-core machine (`torch.set_num_threads(1)`): with two, the
OpenMP barriers stall whenever another job wants a core.

Time-outs are not terminal: store `terminal=False` for a transition that ended an episode only
because of a step limit, and it bootstraps from its next observation.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

CHECKPOINT_FORMAT = "knot-sac-v2"
_OLD_FORMAT = "knot-sac-v1"  # two torch.optim.Adam, the critic updated before the actor: still read
POLICY_FORMAT = "knot-sac-policy-v1"  # the actor only: what ships, for acting


# ----------------------------------------------------------------------------------------------
# Hyper-parameters
# ----------------------------------------------------------------------------------------------
@dataclass
class SACConfig:
    """Every SAC hyper-parameter, in one place."""

    # The defaults are the settings the rope skills train with (`knot train`'s options are generated
    # from these fields): 2x256 networks, lr 1e-3, batch 256, two gradient steps per real curve,
    # gamma 0.95 (episodes last at most 7 curves), alpha from 0.1 so that the entropy bonus does not
    # swamp the +-1 rewards early on, entropy target -2.
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths, shared by the actor and each critic."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the (fused) twin critics."""
    alpha_lr: float = 1e-3
    """Adam learning rate of log(alpha), the entropy coefficient."""
    gamma: float = 0.95
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor: target <- (1 - tau) * target + tau * online, after every critic step."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_starts: int = 500
    """`update()` does nothing until the buffer holds this many transitions (the caller usually
    acts with `random_action()` until then)."""
    utd: float = 2.0
    """Update-to-data ratio: critic gradient steps per environment step passed to `update()`.
    Fractions accumulate (0.5 = one gradient step every second call)."""
    sequential_update: bool = False
    """True: the critic takes its Adam step first and the actor's loss runs the updated critic
    (SB3, CleanRL, and knot-sac-v1 checkpoints, which load with it set).  False: the losses are
    summed and take one backward pass and one Adam step (`knot bench sac` compares both)."""
    n_critics: int = 2
    """Number of Q heads in the ensemble; the target uses the minimum over them."""
    init_alpha: float = 0.1
    """Initial entropy coefficient."""
    autotune: bool = True
    """Learn alpha so that the policy entropy tracks `target_entropy`; else alpha stays fixed."""
    target_entropy: float | None = -2.0
    """Entropy target; None (`auto` on the command line) means -act_dim."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log standard deviation (clamped into [min, max])."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log standard deviation."""
    bf16_matmul: bool | None = None
    """CPU: let oneDNN compute float32 matmuls with bfloat16 inputs and float32 accumulation (AMX),
    inside `act` and `update` only.  Every tensor, weight and optimiser state stays float32; the
    products lose precision as with TF32 on GPUs.  None (`auto`) = on where the CPU has AMX and every
    hidden layer is >= 128 wide (where it pays), else off."""

    def validate(self) -> "SACConfig":
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive widths, got {self.hidden}")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "utd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if not 0 < self.tau <= 1:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if not 1 <= len(self.hidden) <= 16 or any(int(h) > 4096 for h in self.hidden):
            raise ValueError(f"hidden must be 1 to 16 widths of at most 4096, got {list(self.hidden)}")
        for name, lo, hi in (("batch_size", 1, 2**20), ("n_critics", 1, 64), ("learning_starts", 0, 10**12)):
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi:,}], got {getattr(self, name)}")
        if not self.log_std_min < self.log_std_max:
            raise ValueError(f"log_std_min ({self.log_std_min}) must be below log_std_max ({self.log_std_max})")
        self.hidden = tuple(int(h) for h in self.hidden)
        return self


MAX_CREDIT = 1000.0  # gradient steps a loaded agent may owe: a damaged checkpoint never stalls a run


# ----------------------------------------------------------------------------------------------
# Replay buffer
# ----------------------------------------------------------------------------------------------
class ReplayBuffer:
    """A numpy ring buffer of (obs, act, rew, next_obs, terminal) transitions, float32.

    `add` takes one transition or a batch (leading dimension), so relabelled (hindsight) copies
    are added like any others.  `terminal` is 1 only for true terminal states; time-outs are 0.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, seed: int = 0):
        if obs_dim < 1 or act_dim < 1 or capacity < 1:
            raise ValueError("obs_dim, act_dim and capacity must be >= 1")
        self.obs_dim, self.act_dim, self.capacity = int(obs_dim), int(act_dim), int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros(capacity, np.float32)
        self.terminal = np.zeros(capacity, np.float32)
        self.ptr = 0  # next slot to write
        self.size = 0
        self.rng = np.random.default_rng(seed)
        self._out: dict[int, tuple[np.ndarray, ...]] = {}  # preallocated sample arrays per batch size

    def __len__(self) -> int:
        return self.size

    def add(self, obs, act, rew, next_obs, terminal) -> None:
        obs = np.asarray(obs, np.float32).reshape(-1, self.obs_dim)
        n = len(obs)
        next_obs = np.asarray(next_obs, np.float32).reshape(n, self.obs_dim)
        act = np.asarray(act, np.float32).reshape(n, self.act_dim)
        rew = np.asarray(rew, np.float32).reshape(n)
        terminal = np.asarray(terminal, np.float32).reshape(n)
        if n > self.capacity:  # only the newest `capacity` survive anyway
            obs, next_obs, act, rew, terminal = (x[-self.capacity:] for x in (obs, next_obs, act, rew, terminal))
            n = self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        self.obs[idx], self.next_obs[idx], self.act[idx] = obs, next_obs, act
        self.rew[idx], self.terminal[idx] = rew, terminal
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> tuple[np.ndarray, ...]:
        """Uniform minibatch (obs, act, rew, next_obs, terminal), with replacement.

        The arrays are preallocated and reused: they are overwritten by the next `sample` call
        of the same batch size (copy them if you keep them)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=batch_size)
        out = self._out.get(batch_size)
        if out is None:
            out = self._out[batch_size] = (
                np.empty((batch_size, self.obs_dim), np.float32), np.empty((batch_size, self.act_dim), np.float32),
                np.empty(batch_size, np.float32), np.empty((batch_size, self.obs_dim), np.float32),
                np.empty(batch_size, np.float32))
        for src, dst in zip((self.obs, self.act, self.rew, self.next_obs, self.terminal), out):
            np.take(src, idx, axis=0, out=dst)
        return out

    def state_dict(self) -> dict:
        n = self.size
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "capacity": self.capacity,
                "ptr": self.ptr, "size": n, "rng": json.dumps(self.rng.bit_generator.state),
                "obs": torch.from_numpy(self.obs[:n].copy()), "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
                "act": torch.from_numpy(self.act[:n].copy()), "rew": torch.from_numpy(self.rew[:n].copy()),
                "terminal": torch.from_numpy(self.terminal[:n].copy())}

    def load_state_dict(self, sd: dict) -> None:
        if (sd["obs_dim"], sd["act_dim"], sd["capacity"]) != (self.obs_dim, self.act_dim, self.capacity):
            raise ValueError(f"buffer shape mismatch: checkpoint has obs {sd['obs_dim']}, act {sd['act_dim']}, "
                             f"capacity {sd['capacity']}; this buffer {self.obs_dim}, {self.act_dim}, {self.capacity}")
        n, ptr = int(sd["size"]), int(sd["ptr"])
        if not (0 <= n <= self.capacity and 0 <= ptr < self.capacity):
            raise ValueError(f"buffer size {n} or position {ptr} outside its capacity {self.capacity}")
        self.size, self.ptr = n, ptr
        for name in ("obs", "next_obs", "act", "rew", "terminal"):
            getattr(self, name)[:n] = sd[name].numpy()
        self.rng.bit_generator.state = json.loads(sd["rng"])



# ----------------------------------------------------------------------------------------------
# Networks
# ----------------------------------------------------------------------------------------------
def _uniform_(t: torch.Tensor, fan_in: int) -> torch.Tensor:
    """nn.Linear's default initialisation, U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    bound = 1.0 / math.sqrt(fan_in)
    return nn.init.uniform_(t, -bound, bound)


class Actor(nn.Module):
    """MLP -> (mean, log_std) of a Gaussian; actions are tanh(sample), in [-1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig):
        super().__init__()
        sizes = (obs_dim, *cfg.hidden)
        self.body = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(sizes[-1], 2 * act_dim)  # mean and log_std in one matmul
        self.log_std_min, self.log_std_max = cfg.log_std_min, cfg.log_std_max
        # log N(u; mean, std) = -eps^2/2 - log std - log(2 pi)/2, summed over act_dim, and the tanh
        # Jacobian log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)): the constants, gathered.
        self.log_prob_const = act_dim * (0.5 * math.log(2 * math.pi) + 2 * math.log(2))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = obs
        for layer in self.body:
            h = F.relu(layer(h), inplace=True)
        mean, log_std = self.head(h).chunk(2, dim=-1)
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised action a = tanh(u), u = mean + std * eps, and log pi(a|s)."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=gen, device=mean.device)
        u = torch.addcmul(mean, log_std.exp(), eps)
        # log pi(a|s) = log N(u; mean, std) - log(1 - tanh(u)^2), summed over action dimensions
        log_prob = (2.0 * (u + F.softplus(-2.0 * u)) - log_std - 0.5 * eps.square()).sum(-1) - self.log_prob_const
        return torch.tanh(u), log_prob


class QEnsemble(nn.Module):
    """`n` independent Q(s, a) MLPs evaluated together: every hidden layer is one batched matmul
    over stacked weights (n, in, out).  forward(obs (B, o), act (B, a)) -> Q values (n, B)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig):
        super().__init__()
        n, sizes = cfg.n_critics, (obs_dim + act_dim, *cfg.hidden)
        self.weights = nn.ParameterList(_uniform_(nn.Parameter(torch.empty(n, i, o)), i) for i, o in zip(sizes[:-1], sizes[1:]))
        self.biases = nn.ParameterList(_uniform_(nn.Parameter(torch.empty(n, 1, o)), i) for i, o in zip(sizes[:-1], sizes[1:]))
        self.out_w = _uniform_(nn.Parameter(torch.empty(n, 1, sizes[-1])), sizes[-1])  # output layer, one row per head
        self.out_b = _uniform_(nn.Parameter(torch.empty(n, 1)), sizes[-1])
        self.n = n

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=-1)
        h = x.expand(self.n, *x.shape)  # (n, B, in): every head sees the same input, no copy
        for w, b in zip(self.weights, self.biases):
            h = F.relu(torch.baddbmm(b, h, w), inplace=True)  # in place: the op before does not need its output
        return torch.linalg.vecdot(h, self.out_w) + self.out_b  # a 1-wide layer: cheaper than a matmul


# ----------------------------------------------------------------------------------------------
# Optimiser
# ----------------------------------------------------------------------------------------------
class Adam:
    """Adam (Kingma & Ba 2015) over parameter groups with their own learning rates.

    The arithmetic and the kernel are those of `torch.optim.Adam(fused=True)` (bias-corrected, no
    weight decay); what is left out is its per-call bookkeeping, which at this network size costs
    as much as the kernel.  `step()` updates every group whose parameters have gradients, then
    sets those gradients to None (there is no separate zero_grad)."""

    def __init__(self, groups: list[tuple[list[torch.Tensor], float]], betas=(0.9, 0.999), eps: float = 1e-8):
        self.groups = [(list(params), float(lr)) for params, lr in groups]
        self.betas, self.eps = (float(betas[0]), float(betas[1])), float(eps)
        self.exp_avg = [[torch.zeros_like(p) for p in ps] for ps, _ in self.groups]
        self.exp_avg_sq = [[torch.zeros_like(p) for p in ps] for ps, _ in self.groups]
        # the fused kernel takes one step counter per tensor (float32, on the tensor's device)
        self.steps = [[torch.zeros((), device=p.device) for p in ps] for ps, _ in self.groups]

    def step(self) -> None:
        for (params, lr), m, v, t in zip(self.groups, self.exp_avg, self.exp_avg_sq, self.steps):
            grads = [p.grad for p in params]
            if grads[0] is None:  # this group took no part in the loss (e.g. a delayed actor)
                continue
            torch._foreach_add_(t, 1.0)
            torch._fused_adam_(params, grads, m, v, [], t, lr=lr, beta1=self.betas[0], beta2=self.betas[1],
                               weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)
            for p in params:
                p.grad = None

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "steps": self.steps}

    def load_state_dict(self, sd: dict) -> None:
        """Copy in a `state_dict()`; an entry None (a tensor never stepped) stays zero."""
        for name in ("exp_avg", "exp_avg_sq", "steps"):
            mine, theirs = getattr(self, name), sd[name]
            if [len(g) for g in theirs] != [len(g) for g in mine] or any(
                    x is not None and x.shape != y.shape for g, h in zip(theirs, mine) for x, y in zip(g, h)):
                raise ValueError("optimiser state does not match the networks")
            with torch.no_grad():
                for g, h in zip(theirs, mine):
                    for x, y in zip(g, h):
                        y.copy_(x) if x is not None else y.zero_()


# ----------------------------------------------------------------------------------------------
# The agent
# ----------------------------------------------------------------------------------------------
def _has_amx() -> bool:
    try:
        return bool(torch.cpu._is_amx_tile_supported())
    except Exception:  # private API: absent or changed means no
        return False


def exact_forward(module: nn.Module, *inputs: torch.Tensor):
    """`module(*inputs)` with its parameters and buffers cast to float64 (inputs: float64 tensors).
    Kernels differ between CPUs (AVX2, AVX-512, AMX) in their float32 rounding; in float64 those
    differences stay near 1e-16, so outputs rounded to float32 agree bit for bit on any CPU except
    with a probability of about 1e-8 per number. torch's scalar float64 normal sampler is the same
    on every CPU too, unlike its vectorised float32 one."""
    params = {k: v.double() if v.is_floating_point() else v for k, v in module.state_dict().items()}
    return torch.func.functional_call(module, params, inputs)


@contextmanager
def matmul_precision(bf16: bool):
    """Within the block, float32 CPU matmuls run as bfloat16 x bfloat16 -> float32 (oneDNN/AMX)
    when `bf16`; the previous process-wide setting is restored on exit."""
    if not bf16:
        yield
        return
    previous = torch.backends.mkldnn.matmul.fp32_precision
    torch.backends.mkldnn.matmul.fp32_precision = "bf16"
    try:
        yield
    finally:
        torch.backends.mkldnn.matmul.fp32_precision = previous


class SAC:
    """Soft Actor-Critic agent: `act`, `update(buffer)`, `save`, `SAC.load`."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig | None = None, seed: int = 0):
        self.cfg = cfg = dataclasses.replace(cfg or SACConfig()).validate()
        if obs_dim < 1 or act_dim < 1:
            raise ValueError("obs_dim and act_dim must be >= 1")
        self.obs_dim, self.act_dim, self.seed = int(obs_dim), int(act_dim), int(seed)
        self.device = torch.device("cpu")
        auto = _has_amx() and min(cfg.hidden) >= 128  # below that width the conversions cost more
        self.bf16_matmul = auto if cfg.bf16_matmul is None else bool(cfg.bf16_matmul)
        with torch.random.fork_rng(devices=[]):  # seeded initial weights, global RNG untouched
            torch.manual_seed(seed)
            self.actor = Actor(obs_dim, act_dim, cfg).to(self.device)
            self.critic = QEnsemble(obs_dim, act_dim, cfg).to(self.device)
            self.critic_target = QEnsemble(obs_dim, act_dim, cfg).to(self.device)
        self.gen = torch.Generator(self.device).manual_seed(seed)  # all sampling noise
        self.np_rng = np.random.default_rng(seed)  # for random_action()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        self.log_alpha = torch.tensor(math.log(cfg.init_alpha), device=self.device, requires_grad=True)
        self.target_entropy = float(-act_dim if cfg.target_entropy is None else cfg.target_entropy)
        # One optimiser, three groups: the critics, the actor, log(alpha).
        self.opt = Adam([(self._critic_params, cfg.critic_lr), (list(self.actor.parameters()), cfg.actor_lr),
                         ([self.log_alpha], cfg.alpha_lr)])
        self.n_updates = 0  # critic gradient steps taken
        self.n_actor_updates = 0
        self.utd_credit = 0.0  # fractional gradient steps owed (utd accumulation)
        self.policy_only = False  # loaded from a `save_policy` file: acts, cannot learn

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    # -- acting ---------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False, exact: bool = False) -> np.ndarray:
        """Action(s) in [-1, 1] for obs (obs_dim,) or (B, obs_dim); same leading shape out.
        `exact`: the forward pass and the noise in float64, rounded to float32 at the end, so that
        every CPU gives the same actions (see `exact_forward`); without it, float32 kernels and
        bf16 matmuls differ between CPUs in the last bits, which the rope turns into other curves."""
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device)
        single = o.ndim == 1
        o = o.reshape(-1, self.obs_dim)
        if exact:
            a = self._act_exact(o.double(), deterministic)
        else:
            with matmul_precision(self.bf16_matmul):
                if deterministic:
                    a = torch.tanh(self.actor(o)[0])
                else:
                    a = self.actor.sample(o, self.gen)[0]
        a = a.cpu().numpy()
        return a[0] if single else a

    def _act_exact(self, o: torch.Tensor, deterministic: bool) -> torch.Tensor:
        """float32 actions for float64 observations (B, obs_dim), computed in float64."""
        mean, log_std = exact_forward(self.actor, o)
        u = mean if deterministic else torch.addcmul(
            mean, log_std.exp(), torch.randn(mean.shape, generator=self.gen, dtype=torch.float64))
        return torch.tanh(u).float()

    def random_action(self, n: int | None = None) -> np.ndarray:
        """Uniform random action(s) in [-1, 1] (before `learning_starts`)."""
        shape = (self.act_dim,) if n is None else (n, self.act_dim)
        return self.np_rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)

    # -- learning -------------------------------------------------------------------------------
    def update(self, buffer: ReplayBuffer, env_steps: int = 1) -> dict:
        """Credit `env_steps * utd` gradient steps and take the whole ones owed.

        Returns the losses of the last step taken ({} when none was taken, e.g. before
        `learning_starts`)."""
        if self.policy_only:
            raise ValueError("this agent was loaded from a policy-only file: it can act but not learn")
        if len(buffer) < max(self.cfg.learning_starts, 1):
            return {}
        self.utd_credit += self.cfg.utd * env_steps
        info = {}
        with matmul_precision(self.bf16_matmul):
            while self.utd_credit >= 1.0:
                self.utd_credit -= 1.0
                info = self.gradient_step(buffer.sample(self.cfg.batch_size))
        return {k: float(v) for k, v in info.items()}

    def gradient_step(self, batch) -> dict:
        """One critic step, one actor and alpha step, and the Polyak update, on
        batch = (obs, act, rew, next_obs, terminal) numpy arrays.  Returns 0-d tensors.

        By default the losses are summed and take one backward pass and one Adam step, so the
        actor's loss sees the critic as it was before this step's update.  With
        `sequential_update` the critic steps first and the actor's loss sees the updated critic,
        as in SB3 and CleanRL.  Both descend the same losses."""
        cfg, dev = self.cfg, self.device
        obs, act, rew, next_obs, term = (torch.from_numpy(x).to(dev) for x in batch)
        alpha = self.log_alpha.detach().exp()

        # Critic: y = r + gamma (1 - terminal) (min_i Q'_i(s', a') - alpha log pi(a'|s')),  a' ~ pi(.|s')
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(next_obs, self.gen)
            q_next = self.critic_target(next_obs, next_act).amin(0) - alpha * next_logp
            y = rew + cfg.gamma * (1.0 - term) * q_next
        q = self.critic(obs, act)  # (n_critics, B)
        loss = critic_loss = F.mse_loss(q, y.expand_as(q)) * q.shape[0]  # sum over heads of each head's MSE
        self.n_updates += 1
        info = {"critic_loss": critic_loss.detach(), "q": q.detach().mean()}
        if cfg.sequential_update:
            self._backward_step(critic_loss)
            loss = None

        # Actor: minimise E[alpha log pi(a|s) - min_i Q_i(s, a)], a ~ pi(.|s).  The critic runs with
        # its weights frozen, so this loss reaches the actor through a and trains no critic weight.
        new_act, logp = self.actor.sample(obs, self.gen)
        for p in self._critic_params:
            p.requires_grad_(False)
        q_pi = self.critic(obs, new_act).amin(0)
        for p in self._critic_params:
            p.requires_grad_(True)
        actor_loss = (alpha * logp - q_pi).mean()
        loss = actor_loss if loss is None else loss + actor_loss
        entropy = -logp.detach().mean()
        info["actor_loss"], info["entropy"] = actor_loss.detach(), entropy
        # Alpha: minimise -log(alpha) (log pi + target_entropy), so alpha falls while the entropy
        # is above its target and rises while below.  The loss is linear in log(alpha): its
        # gradient is written out, no backward pass.
        if cfg.autotune:
            self.log_alpha.grad = entropy - self.target_entropy
        self._backward_step(loss)
        self.n_actor_updates += 1

        # Targets: Polyak averaging, target <- target + tau (online - target), one fused op
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)
        info["alpha"] = alpha
        return info

    def _backward_step(self, loss: torch.Tensor) -> None:
        """Back-propagate and step every group that has gradients (critics; actor, alpha)."""
        loss.backward()
        self.opt.step()

    # -- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "obs_dim": self.obs_dim, "act_dim": self.act_dim, "seed": self.seed,
            "config": dataclasses.asdict(self.cfg),
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "opt": self.opt.state_dict(),
            "n_updates": self.n_updates, "n_actor_updates": self.n_actor_updates, "utd_credit": self.utd_credit,
            "torch_rng": self.gen.get_state(), "np_rng": json.dumps(self.np_rng.bit_generator.state),
        }

    def load_state_dict(self, sd: dict) -> None:
        if not isinstance(sd, dict) or sd.get("format") not in (CHECKPOINT_FORMAT, _OLD_FORMAT):
            raise ValueError(f"not a {CHECKPOINT_FORMAT} state dict")
        if (sd["obs_dim"], sd["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(f"checkpoint is for obs_dim {sd['obs_dim']}, act_dim {sd['act_dim']}; "
                             f"this agent has {self.obs_dim}, {self.act_dim}")
        self.actor.load_state_dict(sd["actor"])
        self.critic.load_state_dict(sd["critic"])
        self.critic_target.load_state_dict(sd["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(sd["log_alpha"])
        self.opt.load_state_dict(_opt_from_v1(sd) if sd["format"] == _OLD_FORMAT else sd["opt"])
        # A run resumes with the update order it was trained with (v1 knew only the sequential one).
        self.cfg = dataclasses.replace(self.cfg, sequential_update=bool(sd["config"].get("sequential_update", True)))
        self.n_updates, self.n_actor_updates = int(sd["n_updates"]), int(sd["n_actor_updates"])
        self.utd_credit = float(sd["utd_credit"])
        if not (0 <= self.utd_credit <= MAX_CREDIT and 0 <= self.n_actor_updates <= self.n_updates <= 10**12):
            raise ValueError(f"its update counts are out of range (utd_credit {sd['utd_credit']!r}, n_updates "
                             f"{sd['n_updates']!r}, n_actor_updates {sd['n_actor_updates']!r})")
        self.gen.set_state(sd["torch_rng"])
        self.np_rng.bit_generator.state = json.loads(sd["np_rng"])

    def policy_state_dict(self) -> dict:
        """The actor alone (about a tenth of `state_dict`): what ships.  `SAC.load` reads it back as
        an agent that can `act` but not `update` (its critics are untrained)."""
        return {"format": POLICY_FORMAT, "obs_dim": self.obs_dim, "act_dim": self.act_dim, "seed": self.seed,
                "config": dataclasses.asdict(self.cfg), "actor": self.actor.state_dict()}

    @classmethod
    def load(cls, path: str | os.PathLike, file=None):
        """Rebuild an agent from a saved `state_dict()` or `policy_state_dict()` (leaving the
        process's torch threads alone; `file`: see `load_checkpoint`).  A corrupt or foreign file
        raises ValueError."""
        sd = load_checkpoint(path, file)
        try:
            agent = cls(sd["obs_dim"], sd["act_dim"], config_from_dict(sd["config"]), seed=sd["seed"])
            if sd["format"] == POLICY_FORMAT:
                agent.actor.load_state_dict(sd["actor"])
                agent.policy_only = True
            else:
                agent.load_state_dict(sd)
            if not all(torch.isfinite(p).all() for p in agent.actor.parameters()):
                raise ValueError("NaN or inf weights in the actor")
        except (KeyError, TypeError, RuntimeError, ValueError, IndexError) as e:
            msg = " ".join(str(e).split())[:300]  # one line
            raise ValueError(f"{os.fspath(path)}: damaged {sd.get('format')} file ({type(e).__name__}: {msg})") from None
        return agent


# Options that earlier files recorded and this file no longer has, with the value it still
# reproduces (torch_threads only set the process's threads: any value is dropped).
_RETIRED = {"policy_delay": 1, "critic_layernorm": False, "critic_dropout": 0.0, "grad_clip": None, "device": "cpu"}


def config_from_dict(d: dict) -> SACConfig:
    """The SACConfig a checkpoint recorded (ValueError for an option this file cannot reproduce)."""
    d = dict(d)
    d.pop("torch_threads", None)
    for k, v in _RETIRED.items():
        if k in d and d.pop(k) != v:
            raise ValueError(f"it was trained with {k}, which this version of sac.py no longer has")
    return SACConfig(**{**d, "hidden": tuple(d["hidden"])}).validate()


def _opt_from_v1(sd: dict) -> dict:
    """A knot-sac-v1 checkpoint's two torch.optim.Adam states (critics; actor + log alpha) as the
    state of our `Adam` (groups critics, actor, log alpha), so that old runs resume."""
    groups = [sd["critic_opt"]["param_groups"][0]["params"], *(g["params"] for g in sd["actor_opt"]["param_groups"])]
    states = [sd["critic_opt"]["state"], sd["actor_opt"]["state"], sd["actor_opt"]["state"]]
    out = {"exp_avg": [], "exp_avg_sq": [], "steps": []}
    for ids, st in zip(groups, states):
        for name, key in (("exp_avg", "exp_avg"), ("exp_avg_sq", "exp_avg_sq"), ("steps", "step")):
            out[name].append([torch.as_tensor(st[i][key], dtype=torch.float32) if i in st else None for i in ids])
    return out


def load_checkpoint(path: str | os.PathLike, file=None) -> dict:
    """torch.load(weights_only=True) of a SAC checkpoint, with a one-line ValueError for anything
    that is not one (FileNotFoundError if the file is missing). `file`: `path` already opened in
    binary by the caller (knot opens its inputs so that a FIFO or a device is never read)."""
    path = os.fspath(path)
    if file is None and not os.path.exists(path):
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        with warnings.catch_warnings():  # e.g. "pickle protocol 4" on foreign files: we raise below
            warnings.simplefilter("ignore")
            sd = torch.load(path if file is None else file, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle/zip errors of every kind
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{path}: not a readable torch checkpoint ({first[:200]})") from None
    if not isinstance(sd, dict) or sd.get("format") not in (CHECKPOINT_FORMAT, _OLD_FORMAT, POLICY_FORMAT):
        raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint (foreign file)")
    return sd
