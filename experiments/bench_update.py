"""One MAFIS update, ours and the authors' (LAMDA-RL/MAFIS, PyTorch), timed in one command.

    python -m experiments.bench_update --authors third_party/mafis_authors \\
        --out experiments/results/bench_update.json

Shapes: continuous = MaMuJoCo Ant 2x4 as in the paper (2 agents, obs 113,
state 111, action 4; 1000 expert + 1000 replay transitions, N = 20 samples, K = 25
Langevin steps, critic MLP 256x256; theirs: ``SoftTwinContinuousQCritic.train_MAFIS`` then
``soft_update``, as their runner calls it); discrete = MPE simple_spread (3 agents, obs
18, state 54, 5 actions, 32 episodes x 26 steps, GRU 64, mixer 256; theirs:
``IQLearner.train``). Random inputs of those shapes (the cost does not depend on values).

Ours runs the online-shaped update ``update(key, state, expert_batch, replay_batch)`` with
1000 + 1000 transitions, as theirs (every one of the 2000 rows gets N samples at s and s').

Reported per case: median ms of >= 20 updates after warm-up (each call blocked on its
result), the analytic FLOP count (multiply-adds x 2, breakdown in ``flops``), the implied
TFLOP/s, and per variant (sampler implementation x matmul precision x tiling) the time of
the update and of the sampler alone, plus the loss and gradient relative to the fp32
reference on the same batch and key (accuracy guard). A matmul probe in the same command
gives the card's rates. The authors' code is imported from ``--authors`` (kept
git-ignored; a few stand-ins are built here so it imports without their env stack).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import traceback
from pathlib import Path
from types import SimpleNamespace
from typing import Literal

import numpy as np
import tyro

from mafis_jax.results import write_results

T0 = time.perf_counter()

# ---- shapes ------------------------------------------------------------------------------

CONT = dict(num_agents=2, obs_size=113, state_size=111, act_dim=4, batch_expert=1000, batch_replay=1000,
            num_samples=20, num_steps=25, hidden=(256, 256), alpha=0.5)
DISC = dict(num_agents=3, obs_size=18, state_size=54, num_actions=5, episodes=32, steps=26, gru=64, mixer=256,
            alpha=0.2)

VARIANTS = {  # name -> SGLDConfig overrides (continuous)
    "xla_fp32": dict(implementation="xla", precision="float32"),
    "xla_tf32": dict(implementation="xla", precision="tf32"),
    "xla_bf16": dict(implementation="xla", precision="bfloat16"),
    "pallas_tf32": dict(implementation="pallas", precision="tf32", pallas_num_warps=8),
    "pallas_bf16": dict(implementation="pallas", precision="bfloat16", pallas_num_warps=4),
    "pallas_bf16_b128_w8": dict(implementation="pallas", precision="bfloat16", pallas_block_rows=128, pallas_num_warps=8),
    "pallas_bf16_b32_w4": dict(implementation="pallas", precision="bfloat16", pallas_block_rows=32, pallas_num_warps=4),
    "pallas_bf16_b64_w8": dict(implementation="pallas", precision="bfloat16", pallas_block_rows=64, pallas_num_warps=8),
    "pallas_tf32_b128_w8": dict(implementation="pallas", precision="tf32", pallas_block_rows=128, pallas_num_warps=8),
    "pallas_fp32": dict(implementation="pallas", precision="float32", pallas_num_warps=4),
    # the top layer fused by column blocks, W held in shared memory (fails to compile on an H100: 256 KB)
    "pallas_bf16_c64_b64_w8": dict(implementation="pallas", precision="bfloat16", pallas_chunk=64, pallas_num_warps=8),
    "pallas_bf16_c64_b64_w4": dict(implementation="pallas", precision="bfloat16", pallas_chunk=64, pallas_num_warps=4),
    "pallas_bf16_c32_b64_w4": dict(implementation="pallas", precision="bfloat16", pallas_chunk=32, pallas_num_warps=4),
    "pallas_bf16_c64_b128_w8": dict(implementation="pallas", precision="bfloat16", pallas_chunk=64,
                                    pallas_block_rows=128, pallas_num_warps=8),
    "pallas_tf32_c32_b64_w8": dict(implementation="pallas", precision="tf32", pallas_chunk=32, pallas_num_warps=8),
    # bf16 products as well as operands: half the bytes each lax.scan step writes and reads back
    "xla_bf16out": dict(implementation="xla", precision="bfloat16_out"),
    # the top layer's column blocks re-read from L2 at every step ("s"), so that Triton does not
    # hoist all of W (and its transposed layout) into shared memory
    **{f"pallas_bf16_s{c}_b{b}_w{w}": dict(implementation="pallas", precision="bfloat16", pallas_chunk=c,
                                            pallas_stream=True, pallas_block_rows=b, pallas_num_warps=w)
       for c, b, w in ((32, 64, 4), (64, 64, 4), (64, 64, 8), (32, 128, 8), (64, 128, 8), (128, 64, 4),
                       (16, 64, 4), (32, 32, 4))},
}
# Two GEMM kernels per step (forward with the mask, backward with the Langevin step), the K steps a
# lax.scan, by name: pallas_steps_b<rows>_w<warps>_s<stages>_k<contraction block>_n<forward column
# block>_c<backward column block>, e.g. pallas_steps_b128_w8_s3_k64_n128_c64 (see variant_config).
STEPS_FIELDS = {"b": "pallas_block_rows", "w": "pallas_num_warps", "s": "pallas_num_stages", "k": "pallas_block_k",
                "n": "pallas_block_cols", "c": "pallas_chunk"}


def variant_config(name: str) -> dict:
    """SGLDConfig overrides of a named sampler variant (``VARIANTS`` or a pallas_steps tiling)."""
    if name in VARIANTS:
        return VARIANTS[name]
    if name.startswith("pallas_steps"):
        cfg = dict(implementation="pallas_steps", precision="bfloat16")
        for tok in name.removeprefix("pallas_steps").split("_")[1:]:
            if tok[:1] not in STEPS_FIELDS or not tok[1:].isdigit():
                raise ValueError(f"variant {name!r}: bad tiling token {tok!r}; want one of "
                                 f"{', '.join(k + '<int>' for k in STEPS_FIELDS)}")
            cfg[STEPS_FIELDS[tok[0]]] = int(tok[1:])
        return cfg
    raise ValueError(f"unknown sampler variant {name!r}; known: {', '.join(VARIANTS)}, pallas_steps_<tiling>")


DISC_VARIANTS = {"unroll_1": 1, "unroll_full": 0}


def log(*a):
    print(f"[{time.perf_counter() - T0:7.1f}s]", *a, flush=True)


def median_ms(fn, *, warmup: int, repeats: int) -> tuple[float, list[float]]:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts)), [round(x, 3) for x in ts]


# ---- FLOP counts (analytic: 2 per multiply-add, matmul-like terms only) --------------------


def continuous_flops(c: dict) -> dict:
    B = c["batch_expert"] + c["batch_replay"]
    n, N, K, d = c["num_agents"], c["num_samples"], c["num_steps"], c["act_dim"]
    hid = c["hidden"]
    inp = c["obs_size"] + n  # + one-hot agent id
    upper = sum(a * b for a, b in zip(hid[:-1], hid[1:], strict=True))
    rows = B * N * n
    # one Langevin step per row: forward a W_a and the hidden layers, backward the same (w.r.t. a)
    step = 2 * (d * hid[0] + upper) * 2
    sampler = 2 * rows * K * step  # s and s'
    embed = 2 * 2 * B * n * inp * hid[0]  # target critic's observation half, s and s'
    fwd = 2 * (d * hid[0] + upper + hid[-1])  # one Q(a) forward above the embedding
    # loss: Q at 2 x rows samples with grad_a (forward + vjp), then their parameter gradient
    # (backward of forward and of the vjp: ~2x), plus Q at the data and embeddings (x3).
    loss_samples = 2 * rows * (2 * fwd) * 3
    loss_data = B * n * fwd * 3 + 2 * B * n * 2 * inp * hid[0] * 3
    mix = 2 * B * 2 * (c["state_size"] * 256 + 2 * 256 * 256 + 256 * n) * 3
    total = sampler + embed + loss_samples + loss_data + mix
    return {"total": total, "sampler": sampler, "sampler_embed": embed, "loss_samples": loss_samples,
            "loss_data": loss_data, "mixer": mix, "per_row_step": step, "rows": rows,
            "how": "analytic, 2 FLOP per multiply-add, matmul terms only (see continuous_flops)"}


def discrete_flops(c: dict) -> dict:
    E, L, n, H, A = c["episodes"], c["steps"], c["num_agents"], c["gru"], c["num_actions"]
    inp = c["obs_size"] + n
    rows = E * L * n
    agent = 2 * rows * (inp * H + 6 * H * H + H * A)
    m = c["mixer"]
    mixer = 2 * E * L * (c["state_size"] * m + 2 * m * m + m * n)
    total = 3 * (agent + mixer)  # forward + backward (~2x)
    return {"total": total, "agent_fwd": agent, "mixer_fwd": mixer,
            "how": "analytic, 2 FLOP per multiply-add, forward x 3 for forward + backward"}


# ---- ours --------------------------------------------------------------------------------


def _jax():
    import jax

    return jax


def first_step_grads(state):
    """The gradient of the first update from a fresh state: Adam's first moment / (1 - b1)."""
    import optax

    return optax.tree_utils.tree_get(state.opt_state, "mu")


def rel(a, b) -> float:
    import jax
    import jax.numpy as jnp

    da = jnp.sqrt(sum(jnp.sum(jnp.square(x - y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)))
    nb = jnp.sqrt(sum(jnp.sum(jnp.square(y)) for y in jax.tree.leaves(b)))
    return float(da / nb)


class Ours:
    """Our update at one shape; one compiled function per variant."""

    def __init__(self, spec, cfg, num_episodes: int, with_replay: bool = False):
        import jax

        from mafis_jax.algos.mafis import make_mafis
        from mafis_jax.data.synthetic import shaped_demonstrations

        self.spec, self.cfg = spec, cfg
        # on the device, as the trainer holds them (a jitted scan indexes them with traced rows)
        self.demos = jax.device_put(shaped_demonstrations(spec, jax.random.key(0), num_episodes))
        self.make = make_mafis
        algo = make_mafis(cfg, spec)
        self.state0 = jax.jit(algo.init)(jax.random.key(1), self.demos)
        self.batch = jax.jit(algo.sample_batch)(jax.random.key(2), self.demos)
        # online shapes: an expert batch plus a replay batch of the same size (here drawn from the
        # same random data; the cost does not depend on the values)
        self.replay = jax.jit(algo.sample_batch)(jax.random.key(3), self.demos) if with_replay else None

    def algo(self, cfg):
        return self.make(cfg, self.spec)

    def fresh_state(self):
        import jax

        return jax.tree.map(lambda x: x.copy(), self.state0)

    def time_update(self, cfg, *, warmup: int, repeats: int, chunk: int = 0, ref: dict | None = None,
                    profile_dir: Path | None = None) -> dict:
        import jax

        algo = self.algo(cfg)
        if chunk:
            return self.time_chunk(algo, chunk)
        t = time.perf_counter()
        upd = jax.jit(algo.update, donate_argnums=(1,)).lower(
            jax.random.key(3), self.state0, self.batch, self.replay).compile()
        compiled = upd
        compile_s = time.perf_counter() - t
        try:
            ca = compiled.cost_analysis()
            ca = ca[0] if isinstance(ca, (list, tuple)) else ca
            xla_cost = {k: float(ca[k]) for k in ("flops", "bytes accessed") if k in ca}
        except Exception as e:  # noqa: BLE001
            xla_cost = {"error": repr(e)}
        out = {}
        if ref is not None:  # accuracy guard on the same compiled update: fresh state, fixed key
            st, m = upd(jax.random.key(7), self.fresh_state(), self.batch, self.replay)
            out["loss"] = float(m["loss"])
            if ref:
                out["loss_rel"] = abs(out["loss"] - ref["loss"]) / max(abs(ref["loss"]), 1e-12)
                out["grad_rel"] = rel(first_step_grads(st), ref["grads"])
            else:
                out["grads"] = first_step_grads(st)
        keys = list(jax.random.split(jax.random.key(4), warmup + repeats + 8))
        box = {"state": self.fresh_state(), "i": 0}

        def call():
            box["i"] += 1
            box["state"], m = upd(keys[box["i"] % len(keys)], box["state"], self.batch, self.replay)
            jax.block_until_ready(m["loss"])

        ms, all_ms = median_ms(call, warmup=warmup, repeats=repeats)
        if profile_dir is not None:  # a jax.profiler trace (perfetto JSON) of 3 more updates
            profile_dir.mkdir(parents=True, exist_ok=True)
            with jax.profiler.trace(str(profile_dir), create_perfetto_trace=True):
                for _ in range(3):
                    call()
            traces = sorted(profile_dir.rglob("*.json.gz"))
            if traces:  # per-kernel device time of the 3 updates, kept in the JSON
                out["profile_3_updates"] = summarize_trace(str(traces[-1]), top=20)
        out.update({"ms": ms, "all_ms": all_ms, "compile_s": round(compile_s, 2), "xla_cost_analysis": xla_cost})
        return out

    def time_chunk(self, algo, chunk: int, repeats: int = 5) -> dict:
        """ms per update of a trainer-style jitted lax.scan of (sample_batch, update), median of repeats."""
        import jax

        def body(s, k):
            kb, kr, ku = jax.random.split(k, 3)
            replay = None if self.replay is None else algo.sample_batch(kr, self.demos)
            return algo.update(ku, s, algo.sample_batch(kb, self.demos), replay)

        run = jax.jit(lambda s, k: jax.lax.scan(body, s, jax.random.split(k, chunk)), donate_argnums=(0,))
        state, m = run(self.fresh_state(), jax.random.key(5))
        jax.block_until_ready(m)
        ts = []
        for r in range(repeats):
            t = time.perf_counter()
            state, m = run(state, jax.random.key(6 + r))
            jax.block_until_ready(m)
            ts.append((time.perf_counter() - t) / chunk * 1e3)
        return {"trainer_chunk_ms_per_update": float(np.median(ts)), "trainer_chunk_updates": chunk}

    def time_sampler(self, cfg, *, warmup: int, repeats: int) -> dict:
        """The two Langevin calls of one continuous update (s and s'), alone."""
        import jax

        from mafis_jax.algos.mafis import sample_continuous
        from mafis_jax.networks import make_networks

        nets = make_networks(cfg.network, self.spec)
        from mafis_jax.algos.mafis import concat_batches

        st = self.state0
        b = self.batch if self.replay is None else concat_batches(self.batch, self.replay)

        @jax.jit
        def sample(key):
            k1, k2 = jax.random.split(key)
            hp = st.hparams
            k = nets.mixer(st.params.net, st.params.norm, b.global_state)
            a, _ = sample_continuous(nets, cfg, k1, st.target_params.net, st.params.norm, b.obs, k, hp.alpha, hp)
            a2, _ = sample_continuous(nets, cfg, k2, st.target_params.net, st.params.norm, b.next_obs, k, hp.alpha, hp)
            return a, a2

        box = {"i": 0}

        def call():
            box["i"] += 1
            jax.block_until_ready(sample(jax.random.key(box["i"])))

        ms, _ = median_ms(call, warmup=warmup, repeats=repeats)
        return {"sampler_ms": ms}

    def accuracy(self, cfg, ref: dict) -> dict:
        """Loss and first-step gradient vs the fp32 reference, same batch and key."""
        import jax

        algo = self.algo(cfg)
        st, m = jax.jit(algo.update)(jax.random.key(7), self.state0, self.batch, self.replay)
        g = first_step_grads(st)
        out = {"loss": float(m["loss"])}
        if ref:
            out["loss_rel"] = abs(out["loss"] - ref["loss"]) / max(abs(ref["loss"]), 1e-12)
            out["grad_rel"] = rel(g, ref["grads"])
        return out, g


def bench_ours(args, result, save):
    import jax

    from mafis_jax.config import MafisConfig, NetworkConfig, SGLDConfig
    from mafis_jax.types import EnvSpec

    c = CONT
    spec = EnvSpec(env_id="mamujoco/ant_2x4", num_agents=c["num_agents"], obs_size=c["obs_size"],
                   state_size=c["state_size"], episode_length=1000, act_dim=c["act_dim"])
    base = MafisConfig.paper_defaults(
        discrete=False, batch_size=c["batch_expert"],
        network=NetworkConfig(mixer_dropout=0.0, critic_hidden=tuple(c["hidden"])),
        sgld=SGLDConfig(num_samples=c["num_samples"], num_steps=c["num_steps"]),
    )
    ours = Ours(spec, base, 20, with_replay=True)
    assert c["batch_replay"] == c["batch_expert"]
    cont = result.setdefault("continuous", {})
    cont["flops"] = continuous_flops(c)
    variants = result.setdefault("variants", {})
    names = [v for v in args.variants.split(",") if v] if args.variants else list(VARIANTS)
    # fp32 reference for the accuracy guard: every matmul of the update in full fp32
    with jax.default_matmul_precision("highest"):
        ref_cfg = dataclasses.replace(base, sgld=SGLDConfig(**{**dataclasses.asdict(base.sgld), "implementation": "xla",
                                                               "precision": "float32"}))
        r, g = ours.accuracy(ref_cfg, {})
        ref = {"loss": r["loss"], "grads": g}
        cont["reference_loss_fp32_highest"] = r["loss"]
    for name in names:
        if time.perf_counter() - T0 > args.budget_s:
            variants[name] = {"skipped": "time budget"}
            continue
        over = variant_config(name)
        cfg = dataclasses.replace(base, sgld=dataclasses.replace(base.sgld, **over))
        log("continuous", name)
        try:
            prof = Path(args.profile_dir) / name if args.profile_dir and name in args.profile.split(",") else None
            v = ours.time_update(cfg, warmup=args.warmup, repeats=args.repeats, ref=ref, profile_dir=prof)
            if args.sampler:
                v.update(ours.time_sampler(cfg, warmup=2, repeats=10))
            v["tflops"] = cont["flops"]["total"] / (v["ms"] * 1e-3) / 1e12
            v["config"] = over
        except Exception as e:  # noqa: BLE001
            v = {"error": f"{type(e).__name__}: {e}"[:2000], "config": over}
            traceback.print_exc()
        variants[name] = v
        log(name, json.dumps({k: v.get(k) for k in ("ms", "sampler_ms", "loss_rel", "grad_rel", "tflops", "error")}))
        save()
    ok = {k: v for k, v in variants.items() if "ms" in v and v.get("grad_rel", 1) <= 1e-2 and v.get("loss_rel", 1) <= 1e-2}
    if ok:
        best = min(ok, key=lambda k: ok[k]["ms"])
        cont["ours_variant"] = best
        cont["ours_ms"] = ok[best]["ms"]
        cont["tflops"] = ok[best]["tflops"]
        if args.chunk and args.chunk_continuous:
            cfg = dataclasses.replace(base, sgld=dataclasses.replace(base.sgld, **variant_config(best)))
            try:
                cont["ours_trainer_chunk_ms_per_update"] = ours.time_update(
                    cfg, warmup=1, repeats=3, chunk=args.chunk)["trainer_chunk_ms_per_update"]
            except Exception as e:  # noqa: BLE001
                cont["ours_trainer_chunk_error"] = repr(e)[:500]
    save()

    # discrete
    d = DISC
    spec = EnvSpec(env_id="mpe/simple_spread", num_agents=d["num_agents"], obs_size=d["obs_size"],
                   state_size=d["state_size"], episode_length=d["steps"] - 1, num_actions=d["num_actions"])
    disc = result.setdefault("discrete", {})
    disc["flops"] = discrete_flops(d)
    dv = disc.setdefault("variants", {})
    base_d = MafisConfig.paper_defaults(
        discrete=True, batch_size=d["episodes"],
        network=NetworkConfig(gru_hidden=d["gru"], mixer_hidden=(d["mixer"],) * 3),
    )
    ours_d = Ours(spec, base_d, 100)
    for name, unroll in DISC_VARIANTS.items():
        if dv and time.perf_counter() - T0 > args.disc_budget_s:
            dv[name] = {"skipped": "time budget"}
            continue
        cfg = dataclasses.replace(base_d, network=dataclasses.replace(base_d.network, gru_unroll=unroll))
        log("discrete", name)
        try:
            v = ours_d.time_update(cfg, warmup=args.warmup, repeats=args.repeats)
            v["tflops"] = disc["flops"]["total"] / (v["ms"] * 1e-3) / 1e12
        except Exception as e:  # noqa: BLE001
            v = {"error": f"{type(e).__name__}: {e}"[:2000]}
            traceback.print_exc()
        dv[name] = v
        log(name, v.get("ms"), v.get("error"))
        save()
    okd = {k: v for k, v in dv.items() if "ms" in v}
    if okd:
        best = min(okd, key=lambda k: okd[k]["ms"])
        disc["ours_variant"], disc["ours_ms"], disc["tflops"] = best, okd[best]["ms"], okd[best]["tflops"]
        if args.chunk:  # as the trainer runs it: a lax.scan of (sample_batch, update), no dispatch per update
            cfg = dataclasses.replace(base_d, network=dataclasses.replace(base_d.network, gru_unroll=DISC_VARIANTS[best]))
            try:
                r = ours_d.time_update(cfg, warmup=1, repeats=3, chunk=args.chunk)
                disc["ours_trainer_chunk_ms_per_update"] = r["trainer_chunk_ms_per_update"]
                disc["trainer_chunk_updates"] = args.chunk
            except Exception as e:  # noqa: BLE001
                disc["ours_trainer_chunk_error"] = repr(e)[:500]
    save()


# ---- theirs ------------------------------------------------------------------------------


class _Box:  # their code checks the class name "Box" and reads .shape
    def __init__(self, shape):
        self.shape = shape


_Box.__name__ = "Box"


def bench_theirs(args, result, save):
    import torch

    dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if not hasattr(torch, "compile"):  # old torch (CPU dry runs): their module decorates with it
        torch.compile = lambda f=None, **k: f if f is not None else (lambda g: g)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    root = Path(args.authors).resolve()
    result["theirs_info"] = {"torch": torch.__version__, "device": str(dev),
                             "commit": (root / "COMMIT").read_text().strip() if (root / "COMMIT").exists() else None,
                             "tf32_matmul": bool(torch.backends.cuda.matmul.allow_tf32)}
    # continuous
    c = CONT
    B = c["batch_expert"] + c["batch_replay"]
    n = c["num_agents"]
    try:
        sys.path.insert(0, str(root / "mafis_cont"))
        from mafis.algorithms.critics.soft_twin_continuous_q_critic import SoftTwinContinuousQCritic

        a = {"sample_num": c["num_samples"], "critic_lr": 5e-4, "gamma": 0.99, "polyak": 0.005,
             "use_proper_time_limits": True, "batch_size": c["batch_expert"], "noise": 0.5,
             "langevin_steps": c["num_steps"], "alpha": c["alpha"], "langevin_step_size": 0.5,
             "hidden_sizes": list(c["hidden"]), "activation_func": "relu"}
        critic = SoftTwinContinuousQCritic(a, _Box((c["state_size"],)), _Box((c["obs_size"],)),
                                           [_Box((c["act_dim"],))] * n, n, "EP", device=dev)
        rng = np.random.default_rng(0)
        f = lambda *s: rng.standard_normal(s).astype(np.float32)
        obs, nobs = f(n, B, c["obs_size"]), f(n, B, c["obs_size"])
        share, nshare = f(B, c["state_size"]), f(B, c["state_size"])
        act = rng.uniform(-1, 1, (n, B, c["act_dim"])).astype(np.float32)
        done = np.zeros((B, 1), np.float32)
        valid = np.ones((n, B, 1), np.float32)
        gamma = np.full((B, 1), 0.99, np.float32)

        def call():  # as OffPolicyHARunner.train_MAFIS after sampling its buffers
            critic.turn_on_grad()
            loss = critic.train_MAFIS(obs, share, act, done, valid, done, nobs, nshare, gamma)
            critic.turn_off_grad()
            critic.soft_update()
            sync()
            return loss

        t = time.perf_counter()
        call()
        first = time.perf_counter() - t
        log("theirs continuous first call", round(first, 1), "s")
        ms, all_ms = median_ms(call, warmup=args.warmup, repeats=args.theirs_repeats)
        result.setdefault("continuous", {}).update(theirs_ms=ms, theirs_all_ms=all_ms, theirs_first_call_s=round(first, 2))
        log("theirs continuous", ms)
    except Exception as e:  # noqa: BLE001
        traceback.print_exc()
        result.setdefault("continuous", {})["theirs_error"] = f"{type(e).__name__}: {e}"[:2000]
    save()
    # discrete
    d = DISC
    try:
        sys.path.insert(0, str(root / "mafis_discrete" / "src"))
        from components.episode_buffer import EpisodeBatch
        from controllers import REGISTRY as mac_registry
        from learners import REGISTRY as learner_registry

        args_d = SimpleNamespace(
            n_agents=d["num_agents"], n_actions=d["num_actions"], hidden_dim=d["gru"], use_rnn=True, agent="rnn",
            agent_output_type="pi_logits", action_selector="soft_policies", mask_before_softmax=True,
            obs_agent_id=False, obs_last_action=False, mixer="mix", mixing_embed_dim=d["mixer"], dropout=0.5,
            alpha=d["alpha"], name="MAFIS", lr=5e-4, grad_norm_clip=10, learner_log_interval=10000, div="tot",
            gamma=0.99, state_shape=d["state_size"], obs_shape=d["obs_size"], use_cuda=dev.type == "cuda",
            batch_size=d["episodes"],
        )
        scheme = {
            "state": {"vshape": d["state_size"]},
            "obs": {"vshape": d["obs_size"], "group": "agents"},
            "actions": {"vshape": (1,), "group": "agents", "dtype": torch.long},
            "avail_actions": {"vshape": (d["num_actions"],), "group": "agents", "dtype": torch.int},
            "reward": {"vshape": (1,)},
            "terminated": {"vshape": (1,), "dtype": torch.uint8},
        }
        groups = {"agents": d["num_agents"]}
        mac = mac_registry["basic_mac"](scheme, groups, args_d)
        logger = SimpleNamespace(log_stat=lambda *a, **k: None)
        learner = learner_registry["iq_learner"](mac, scheme, logger, args_d)
        if dev.type == "cuda":
            learner.cuda()
        batch = EpisodeBatch(scheme, groups, d["episodes"], d["steps"], device=str(dev))
        td = batch.data.transition_data
        g = torch.Generator(device="cpu").manual_seed(0)
        E, L, nn_, A = d["episodes"], d["steps"], d["num_agents"], d["num_actions"]
        td["obs"].copy_(torch.randn(E, L, nn_, d["obs_size"], generator=g))
        td["state"].copy_(torch.randn(E, L, d["state_size"], generator=g))
        td["actions"].copy_(torch.randint(0, A, (E, L, nn_, 1), generator=g))
        td["avail_actions"].fill_(1)
        td["filled"].fill_(1)
        td["terminated"][:, -2].fill_(1)

        def call_d():
            learner.train(batch, 0, 0)
            sync()

        t = time.perf_counter()
        call_d()
        first = time.perf_counter() - t
        ms, all_ms = median_ms(call_d, warmup=args.warmup, repeats=args.theirs_repeats)
        result.setdefault("discrete", {}).update(theirs_ms=ms, theirs_all_ms=all_ms, theirs_first_call_s=round(first, 2))
        log("theirs discrete", ms)
    except Exception as e:  # noqa: BLE001
        traceback.print_exc()
        result.setdefault("discrete", {})["theirs_error"] = f"{type(e).__name__}: {e}"[:2000]
    save()


# ---- card ----------------------------------------------------------------------------------


def matmul_probe(result, size: int):
    """The card's dense matmul rate (TFLOP/s) at fp32, TF32 and bf16 (JAX, square size^3)."""
    import jax
    import jax.numpy as jnp

    out = {"size": size}
    x = jax.random.normal(jax.random.key(0), (size, size), jnp.float32)
    for name, prec, dt in (("fp32", jax.lax.Precision.HIGHEST, jnp.float32),
                           ("tf32", jax.lax.Precision.HIGH, jnp.float32),
                           ("bf16", jax.lax.Precision.DEFAULT, jnp.bfloat16)):
        xx = x.astype(dt)
        f = jax.jit(lambda a, b, p=prec: jnp.dot(a, b, precision=p, preferred_element_type=jnp.float32))
        ms, _ = median_ms(lambda f=f, xx=xx: jax.block_until_ready(f(xx, xx)), warmup=2, repeats=10)
        out[f"{name}_tflops"] = 2 * size**3 / (ms * 1e-3) / 1e12
    # memory bandwidth: a large copy-like elementwise op (read + write)
    y = jnp.zeros((64 * 1024 * 1024,), jnp.float32)
    g = jax.jit(lambda v: v * 1.0001 + 1.0)
    ms, _ = median_ms(lambda: jax.block_until_ready(g(y)), warmup=2, repeats=10)
    out["hbm_gbps"] = 2 * y.size * 4 / (ms * 1e-3) / 1e9
    result["matmul_probe"] = out
    log("probe", json.dumps(out))


def summarize_trace(path: str, top: int = 15) -> dict:
    """Per-kernel device time of a perfetto trace written with ``--profile-dir`` (GPU streams)."""
    import collections
    import gzip

    d = json.load(gzip.open(path))
    ev = d["traceEvents"] if isinstance(d, dict) else d
    names = {e["pid"]: e["args"]["name"] for e in ev if e.get("ph") == "M" and e.get("name") == "process_name"}
    dev = {pid for pid, nm in names.items() if "/device:" in nm}
    per = collections.Counter()
    count = collections.Counter()
    for e in ev:
        if e.get("ph") == "X" and e["pid"] in dev:
            per[e["name"]] += e.get("dur", 0.0)
            count[e["name"]] += 1
    total = sum(per.values())
    return {"device_us_total": total, "processes": sorted(names[p] for p in dev),
            "top": [{"name": k[:120], "us": round(v, 1), "share": round(v / max(total, 1e-9), 4), "calls": count[k]}
                    for k, v in per.most_common(top)]}


@dataclasses.dataclass(frozen=True, kw_only=True)
class BenchUpdateArgs:
    """Time one MAFIS update, ours and the authors', and write the JSON."""

    authors: str = "third_party/mafis_authors"
    """A copy of LAMDA-RL/MAFIS (git-ignored)."""
    out: str | None = None
    """Results JSON."""
    only: Literal["both", "ours", "theirs"] = "both"
    variants: str = ""
    """Comma-separated continuous variants (default: all)."""
    warmup: int = 3
    repeats: int = 30
    theirs_repeats: int = 20
    chunk: int = 0
    """Also time a trainer-style scan of this many updates (discrete)."""
    chunk_continuous: bool = False
    """... for the continuous best variant too."""
    probe_size: int = 8192
    budget_s: float = 400.0
    """Skip remaining variants past this many seconds."""
    theirs_first: bool = False
    small: bool = False
    """Reduced shapes (CPU dry runs)."""
    profile_dir: str | None = None
    """Write jax.profiler traces (perfetto JSON) here."""
    profile: str = "xla_fp32,pallas_bf16"
    """Variants to trace."""
    disc_budget_s: float = 1e9
    """Skip discrete variants past this many seconds."""
    sampler: bool = False
    """Also time the two Langevin calls alone per variant."""
    summarize: tuple[str, ...] | None = None
    """Print per-kernel time of these perfetto traces and exit."""


def main(argv=None) -> int:
    args = tyro.cli(BenchUpdateArgs, args=argv, prog="python -m experiments.bench_update")
    if args.summarize is not None:
        for path in args.summarize:
            print(path, json.dumps(summarize_trace(path), indent=1))
        return 0
    if args.small:
        CONT.update(batch_expert=32, batch_replay=32, num_samples=4, num_steps=5, hidden=(64, 64))
        DISC.update(episodes=8, mixer=64)

    result: dict = {"command": " ".join(sys.argv),
                    "shapes": {"continuous": {**CONT, "hidden": list(CONT["hidden"])}, "discrete": DISC}}

    def save():  # the provenance (device, JAX version, commit, date) is stamped by write_results
        if args.out:
            write_results(args.out, result)

    order = ["theirs", "ours"] if args.theirs_first else ["ours", "theirs"]
    for part in order:
        if args.only in ("both", part):
            if part == "ours":
                jax = _jax()
                result["jax"] = jax.__version__
                result["jax_device"] = str(jax.devices()[0].device_kind)
                if jax.default_backend() == "gpu":
                    matmul_probe(result, args.probe_size)
                bench_ours(args, result, save)
            else:
                bench_theirs(args, result, save)
    for case in ("continuous", "discrete"):
        r = result.get(case, {})
        if "ours_ms" in r and "theirs_ms" in r:
            r["speedup"] = r["theirs_ms"] / r["ours_ms"]
    if "matmul_probe" in result and "tflops" in result.get("continuous", {}):
        pr = result["matmul_probe"]
        result["continuous"]["fraction_of_probe"] = {k: result["continuous"]["tflops"] / pr[k]
                                                     for k in ("fp32_tflops", "tf32_tflops", "bf16_tflops")}
    save()
    print(json.dumps({k: result.get(k) for k in ("device", "continuous", "discrete")}, indent=1, default=str)[:6000])
    return 0


if __name__ == "__main__":
    sys.exit(main())
