"""The SAC update's cost at the recipe's size, outside the training loop: obs 115, 4 actions, batch
256, 2 x 256 critics and actor, gamma 0.95, UTD 2, from a plain replay buffer and from RLPD's 50/50
mixed one (100,000 online and 150,000 prior rows of random numbers: the cost does not depend on
the values), one torch thread, 5-second bursts. Prints updates/s and ms per update, and the cost of
drawing one batch. Run from the repository root:  python results/skills/learner/update_rate.py"""
import sys, time
sys.path.insert(0, ".")
import numpy as np, torch
import sac, prior

torch.set_num_threads(1)
print("torch", torch.__version__, "cpu capability", torch.backends.cpu.get_cpu_capability(), flush=True)
cfg = sac.SACConfig(gamma=0.95, utd=2.0, target_entropy=-2.0, init_alpha=0.1)
rng = np.random.default_rng(0)


def buffer(n, cap):
    b = sac.ReplayBuffer(115, 4, cap, seed=1)
    b.add(rng.standard_normal((n, 115)).astype(np.float32), rng.uniform(-1, 1, (n, 4)).astype(np.float32),
          rng.standard_normal(n).astype(np.float32), rng.standard_normal((n, 115)).astype(np.float32),
          (rng.random(n) < 0.3).astype(np.float32))
    return b


online, prior_buf = buffer(100_000, 300_000), buffer(150_000, 150_000)
mixed = prior.MixedBuffer(online, prior_buf, 0.5)
agent = sac.SAC(115, 4, cfg, seed=0)
print("bf16 matmuls:", agent.bf16_matmul)
for name, b in (("plain", online), ("mixed", mixed)):
    for _ in range(2):
        t, n = time.perf_counter(), 0
        while time.perf_counter() - t < 5:
            agent.update(b, env_steps=20)
            n += 40
        dt = time.perf_counter() - t
        print(f"{name}: {n / dt:.1f} updates/s, {1000 * dt / n:.2f} ms/update", flush=True)
for name, b in (("plain", online), ("mixed", mixed)):
    t = time.perf_counter()
    for _ in range(500):
        b.sample(256)
    print(f"{name} batch draw: {(time.perf_counter() - t) / 500 * 1000:.3f} ms")
