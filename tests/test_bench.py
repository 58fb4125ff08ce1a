"""Tests of the `knot bench` figures (bench.py) and their commands. Timings are not checked here:
they depend on the machine; the figures' presence, types and the physics checks behind them are."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import bench
import sac
import knot

ROOT = Path(__file__).resolve().parents[1]


# ---- reversal symmetry ----
def _z_two_proportions(k1, n1, k2, n2):
    p = (k1 + k2) / (n1 + n2)
    if p in (0.0, 1.0):
        return 0.0
    return (k1 / n1 - k2 / n2) / math.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))


def _check_reversal(n_pairs, seed):
    with bench.Pool(2) as pool:
        rev = bench.reversal_pairs(n_pairs, seed, pool=pool)
    assert rev["valid_pairs"] == n_pairs
    assert rev["reversal_agreement"] >= 0.95, rev
    z = _z_two_proportions(rev["crossings_low_half"], rev["curves_low_half"],
                           rev["crossings_high_half"], rev["curves_high_half"])
    assert abs(z) < 2.58, rev  # the end-rooted prototype (24 vs 7 of 474) gives z = 3.1
    return rev


def test_reversal_symmetry_fast():
    _check_reversal(40, seed=10)


@pytest.mark.slow
def test_reversal_symmetry_200_pairs():
    rev = _check_reversal(250, seed=11)
    assert rev["crossings_low_half"] + rev["crossings_high_half"] > 0  # the test saw crossings at all


def run_curve_from_straight(sim, curve):
    import rope_sim

    return rope_sim.run_curve(sim, sim.reset(), curve).snapshot


def test_reversal_pairs_without_a_pool_equal_the_pool():
    with bench.Pool(1) as pool:
        a = bench.reversal_pairs(6, seed=3, pool=pool)
    assert bench.reversal_pairs(6, seed=3) == a


# ---- the bench commands ----
def test_bench_sim_cli_reports_every_figure():
    r = CliRunner().invoke(knot.cli, ["bench", "sim", "--curves", "10", "--json"])
    assert r.exit_code == 0, r.output
    fig = json.loads(r.output.strip().splitlines()[-1])
    for key in ("ms_per_curve", "steps_per_curve", "overhead_ratio", "scaling_2_workers", "max_overlap_mm",
                "reversal_agreement"):
        assert isinstance(fig[key], float) and math.isfinite(fig[key]), key
    assert set(bench.SIM_TARGETS) <= set(fig)
    assert fig["steps_per_curve"] > 50 and fig["overhead_ratio"] > 0.5
    assert fig["pool_equals_serial"] and fig["monitor_same_physics"]
    assert sum(fig["start_state_crossings"].values()) == 10
    assert fig["ms_per_curve_two_hand"] > 0 and fig["ms_per_curve_one_hand_interleaved"] > 0
    assert 0 <= fig["held_drift_mm_median"] <= fig["held_drift_mm_max"] and 0 <= fig["held_within_2mm"] <= 1
    assert "two hands" in r.output
    bad = CliRunner().invoke(knot.cli, ["bench", "sim", "--curves", "3"])
    assert bad.exit_code == 2


def test_bench_train_cli_reports_both_loops_and_the_rope_alone(tmp_path):
    r = CliRunner().invoke(knot.cli, ["bench", "train", "--steps", "100", "--workers", "2", "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output.strip().splitlines()[-1])
    s0, s1 = res["staleness_0"], res["staleness_1"]
    for loop in (s0, s1):
        assert loop["curves"] >= 100 and 0 <= loop["learner_idle_share"] <= 1
    assert s0["curves"] == s1["curves"]  # random actions for the first 1,000 curves: the same data
    assert 0 <= s1["updates"] < s0["updates"]  # the overlapped loop's last round is still owed
    assert res["rope_alone_curves_per_s"] > 0 and res["overlap_speedup"] > 0
    assert "overlapped / sequential" in r.output
    assert CliRunner().invoke(knot.cli, ["bench", "train", "--steps", "5"]).exit_code == 2


def test_bench_topology_figures():
    out = bench.bench_topology(0.1)
    assert set(out) == {"pdata_per_s", "pdata_mean_crossings", "graph4_seconds", "graph4_reference_seconds",
                        "graph4_states", "graph4_edges"}
    assert out["pdata_per_s"] > 0 and 0 < out["pdata_mean_crossings"] < 8
    assert out["graph4_states"] == 8541  # the graph to 4 crossings, complete move set
    lines = bench.topology_report(out)
    assert "target >= 20,000" in lines[0] and "8541 states" in lines[1]


def test_bench_sac_config_is_sb3s_algorithm():
    """The Pendulum comparison runs our SAC with the algorithm settings of the SB3 SAC it is
    compared with (SB3's own defaults, read from its signature), not with sac.SACConfig's defaults
    (the rope skills' settings); the command's --lr, --hidden and update order reach it."""
    pytest.importorskip("stable_baselines3")
    import inspect

    from stable_baselines3 import SAC as SB3SAC

    sb3 = {k: p.default for k, p in inspect.signature(SB3SAC.__init__).parameters.items()}
    cfg = bench._sac_bench_config(3e-4, (64, 64), sequential_update=True)
    assert (cfg.actor_lr, cfg.critic_lr, cfg.alpha_lr, cfg.hidden, cfg.sequential_update) == (3e-4, 3e-4, 3e-4, (64, 64), True)
    assert (cfg.batch_size, cfg.learning_starts, cfg.gamma, cfg.tau) == tuple(sb3[k] for k in
                                                                               ("batch_size", "learning_starts", "gamma", "tau"))
    assert cfg.utd == sb3["gradient_steps"] / sb3["train_freq"]  # one gradient step per environment step
    assert sb3["ent_coef"] == "auto" and cfg.autotune and cfg.init_alpha == 1.0  # SB3's 'auto' starts alpha at 1
    assert sb3["target_entropy"] == "auto" and cfg.target_entropy is None  # -act_dim
    assert cfg != sac.SACConfig(actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4, hidden=(64, 64), sequential_update=True)


def test_bench_sac_without_sb3_says_how_to_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "stable_baselines3" else real(name, *a))
    r = CliRunner().invoke(knot.cli, ["bench", "sac", "--steps", "200", "--seeds", "0"])
    assert r.exit_code == 2
    msg = r.output.strip()
    assert len(msg.splitlines()) == 1 and "pip install" in msg and "[test]" in msg, msg
    bad = CliRunner().invoke(knot.cli, ["bench", "sac", "--seeds", "a,b"])
    assert bad.exit_code == 2 and "--seeds" in bad.output


def test_sb3_builds_on_the_spaces_only_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import SAC as SB3SAC

    model = SB3SAC("MlpPolicy", bench._spaces_only_env(7, 2), buffer_size=10, policy_kwargs=dict(net_arch=[8]),
                   device="cpu", verbose=0)
    assert model.observation_space.shape == (7,) and model.action_space.shape == (2,)


def test_bench_imports_no_click_gymnasium_or_sb3():
    code = ("import sys, bench; print(sorted(m for m in ('click', 'gymnasium', 'stable_baselines3') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
