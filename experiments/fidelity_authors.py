"""MAFIS side by side: the authors' PyTorch code and ours, on our demonstrations, in our envs.

    PYTHONPATH=$PWD:/tmp/venv-protocol/lib/python3.11/site-packages \\
        python -m experiments.fidelity_authors --authors third_party/mafis_authors \\
        --tasks mpe/simple_spread --seeds 3 --updates 3000 --eval-every 500

``--authors`` is a copy of LAMDA-RL/MAFIS (``mafis_cont/`` and ``mafis_discrete/src/``; kept
git-ignored, never committed); torch must be importable (the second PYTHONPATH entry above
is a venv with ``pip install torch``). Implementations (``--impls``):

* ``authors`` -- their learners, driven as their loops drive them, on our data:
  - continuous: ``SoftTwinContinuousQCritic.train_MAFIS`` on one expert batch given as both
    halves (their ``OffPolicyHARunner.train_MAFIS`` concatenates an expert and a replay batch,
    ``mafis_cont/mafis/runners/off_policy_ha_runner.py`` 13-74 at 8dcb069; their repo has no
    continuous offline loop), then ``soft_update``. Batches are drawn as their buffer draws
    them (``torch.randperm(size)[:batch]``, ``off_policy_buffer_ep.py`` 56-59). The policy is
    their evaluation sampler (``off_policy_base_runner.py`` 519-553: N Langevin chains of
    their ``langevin_mcmc_s_a`` on the online critic with k = 1, the highest-Q sample).
  - discrete: ``IQLearner.train`` on 32 episodes drawn by their ``ReplayBuffer.sample``,
    sliced to ``max_t_filled`` (``mafis_discrete/src/run.py`` 229-238). Our episodes are laid
    out as their runner stores MPE episodes: T + 1 = 26 slots, the time limit stored as
    ``terminated`` at the last step (``episode_runner.py`` 95, ``gymma.py`` 84-99). The
    policy samples their controller's softmax (``SoftPoliciesSelector``, which ignores test
    mode: ``action_selectors.py`` 66-74), or takes its argmax (``greedy``).
* ``ours_default`` -- our MAFIS with the preset's configuration (protocol ``mafisjax``).
* ``ours_authors_protocol`` -- our MAFIS with ``protocol="authors"``
  (:func:`mafis_jax.config.apply_protocol`).

Shapes: ``--shapes reduced`` (continuous: critic 64x64, batch 256, K = 10, N = 8; discrete:
the paper's GRU 64 and mixer 256) or ``paper`` (critic 256x256, batch 1000, K = 25, N = 20).

All three are evaluated by the same evaluator (:func:`mafis_jax.rollout.make_rollout`: our
env, ``--eval-episodes`` episodes per point, the same keys per seed and update); the
authors' policies run inside it through ``jax.pure_callback``. Discrete rows carry both the
sampled and the greedy curve; ``curve`` is the implementation's own execution rule (sampled
for ``authors`` and ``ours_authors_protocol``, greedy for ``ours_default``).

Output: ``experiments/results/fidelity_authors.json`` (rows: task, implementation, seed,
updates, curve [[update, return], ...], final_return, ...) and
``fidelity_authors_<task>.png``. A row already in the JSON with the same budget is skipped;
the authors' runs checkpoint at every curve point under ``--runs-dir`` and resume.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

REPO = Path(__file__).resolve().parents[1]

IMPLS = ("authors", "ours_authors_protocol", "ours_default")
RESULTS = REPO / "experiments" / "results"
T0 = time.time()


def trained_on(before: str | None) -> str:
    """The devices a run has trained on, in order: this process's device appended to those its
    checkpoint names (``"A, then B"`` after a resume elsewhere), so a row assembled on another
    machine still names where its updates ran."""
    from mafis_jax.hardware import device_name

    now = device_name()
    if before in (None, now):
        return now
    return before if before.endswith(f"then {now}") else f"{before}, then {now}"


def log(*a):
    print(f"[{time.time() - T0:7.1f}s]", *a, flush=True)


# ---- rows --------------------------------------------------------------------------------


def load_rows(path: Path) -> list[dict]:
    return json.loads(path.read_text())["rows"] if path.is_file() else []


def save_rows(path: Path, rows: list[dict], meta: dict) -> None:
    """Write the rows with ``meta``; each row names its own machine, and the header lists them all
    (rows come from several commands, on CPUs and on GPUs)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: (r["task"], IMPLS.index(r["implementation"]), r["seed"]))
    head = {k: v for k, v in meta.items() if k != "device"}
    head["devices"] = sorted({r["device"] for r in rows if r.get("device")})
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({**head, "rows": rows}, indent=1) + "\n")
    tmp.replace(path)


def row_key(r: dict) -> tuple:
    return (r["task"], r["implementation"], r["seed"], r["updates"], r["shapes"])


# ---- shapes --------------------------------------------------------------------------------

SHAPES = {
    "reduced": dict(hidden=(64, 64), batch=256, K=10, N=8),
    "paper": dict(hidden=(256, 256), batch=1000, K=25, N=20),
}
DISCRETE = dict(gru=64, mixer=256, batch=32, alpha=0.2, lr=5e-4, grad_clip=10.0, dropout=0.5)
CONT = dict(alpha=0.5, lr=5e-4, polyak=0.005, noise=0.5, step_size=0.5)


def env_options(task: str) -> dict:
    from mafis_jax.presets import load_preset

    return dict(load_preset(task).env_options)


# ---- the authors' code ------------------------------------------------------------------------


class _Box:
    """The one attribute their constructors read from a gym Box: ``shape``."""

    def __init__(self, shape):
        self.shape = tuple(shape)


_Box.__name__ = "Box"


def import_authors(root: Path):
    os.environ.setdefault("TORCHDYNAMO_DISABLE", "1")  # their sampler is @torch.compile'd; eager is the same math
    import torch

    torch.set_num_threads(1)
    for sub in ("mafis_cont", "mafis_discrete/src"):
        p = str((root / sub).resolve())
        if p not in sys.path:
            sys.path.insert(0, p)
    return torch


class AuthorsContinuous:
    """Their continuous critic, trained offline on flat expert transitions, acting as their evaluator."""

    def __init__(self, torch, spec, shapes: dict, seed: int, device: str = "cpu"):
        from mafis.algorithms.critics.soft_twin_continuous_q_critic import (
            SoftTwinContinuousQCritic,
            langevin_mcmc_s_a,
        )

        self.torch, self.langevin, self.dev = torch, langevin_mcmc_s_a, torch.device(device)
        torch.manual_seed(seed)
        self.shapes, self.n, self.d = shapes, spec.num_agents, spec.act_dim
        self.args = {
            "sample_num": shapes["N"], "critic_lr": CONT["lr"], "gamma": 0.99, "polyak": CONT["polyak"],
            "use_proper_time_limits": True, "batch_size": shapes["batch"], "noise": CONT["noise"],
            "langevin_steps": shapes["K"], "alpha": CONT["alpha"], "langevin_step_size": CONT["step_size"],
            "hidden_sizes": list(shapes["hidden"]), "activation_func": "relu",
        }
        self.critic = SoftTwinContinuousQCritic(
            self.args, _Box((spec.state_size,)), _Box((spec.obs_size,)), [_Box((spec.act_dim,))] * self.n,
            self.n, "EP", device=self.dev,
        )

    def set_data(self, demos):
        from mafis_jax.data.transitions import flatten_transitions

        tr = flatten_transitions(demos)
        f = lambda x: np.asarray(x, np.float32)
        self.obs, self.next_obs = f(tr.obs).transpose(1, 0, 2), f(tr.next_obs).transpose(1, 0, 2)  # [n, M, o]
        self.state, self.next_state = f(tr.global_state), f(tr.next_global_state)
        self.actions = f(tr.actions).transpose(1, 0, 2)
        self.term = np.asarray(tr.terminated, np.float32)[:, None]
        self.size = tr.num_transitions

    def update(self):
        torch, B = self.torch, self.shapes["batch"]
        idx = torch.randperm(self.size).numpy()[:B]  # as OffPolicyBufferEP.sample
        two = lambda x, axis: np.concatenate([x, x], axis=axis)  # the expert batch as both halves
        o, no, a = (two(x[:, idx], 1) for x in (self.obs, self.next_obs, self.actions))
        s, ns, t = (two(x[idx], 0) for x in (self.state, self.next_state, self.term))
        valid = np.ones((self.n, 2 * B, 1), np.float32)
        gamma = np.full((2 * B, 1), 0.99, np.float32)
        self.critic.turn_on_grad()
        loss = self.critic.train_MAFIS(o, s, a, t, valid, t, no, ns, gamma)
        self.critic.turn_off_grad()
        self.critic.soft_update()
        return float(loss[0])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Their get_dec_actions on CPU: obs f32[E, n, o] -> actions f32[E, n, d]."""
        torch, N = self.torch, self.shapes["N"]
        c = self.critic
        c.turn_on_grad()
        x = torch.from_numpy(np.ascontiguousarray(obs.transpose(1, 0, 2))).float().unsqueeze(2).to(self.dev)
        rep = torch.repeat_interleave(x, N, dim=2)  # [n, E, N, o]
        a0 = (2 * torch.rand(rep.shape[0], rep.shape[1], rep.shape[2], self.d) - 1).to(self.dev)
        a = self.langevin(
            c.critic, rep, a0, num_iterations=self.shapes["K"], noise_scale=CONT["noise"], alpha=CONT["alpha"],
            epsilon=CONT["step_size"], grad_clip=10, delta_clip=0.5, margin_clip=1.0,
            sampler_stepsize_init=1, sampler_stepsize_final=1e-5, weight=None,
        )
        with torch.no_grad():
            q = c.critic(rep, a)
        idx = q.max(2)[1].unsqueeze(-1).expand(-1, -1, -1, self.d)
        out = torch.gather(a, 2, idx).squeeze(2).detach().cpu().numpy()  # [n, E, d]
        c.turn_off_grad()
        return out.transpose(1, 0, 2).astype(np.float32)

    def state_dict(self):
        c = self.critic
        return {"critic": c.critic.state_dict(), "critic2": c.critic2.state_dict(), "mixer": c.mixer.state_dict(),
                "target": c.target_critic.state_dict(), "target2": c.target_critic2.state_dict(),
                "opt": c.critic_optimizer.state_dict()}

    def load_state_dict(self, d):
        c = self.critic
        c.critic.load_state_dict(d["critic"])
        c.critic2.load_state_dict(d["critic2"])
        c.mixer.load_state_dict(d["mixer"])
        c.target_critic.load_state_dict(d["target"])
        c.target_critic2.load_state_dict(d["target2"])
        c.critic_optimizer.load_state_dict(d["opt"])


class AuthorsDiscrete:
    """Their IQLearner + BasicMAC (GRU agents, softmax outputs, Mix), trained on our episodes."""

    def __init__(self, torch, spec, seed: int, device: str = "cpu"):
        from components.episode_buffer import ReplayBuffer
        from components.transforms import OneHot
        from controllers import REGISTRY as mac_registry
        from learners import REGISTRY as learner_registry

        self.torch = torch
        torch.manual_seed(seed)
        np.random.seed(seed)  # their ReplayBuffer.sample draws with np.random.choice
        D = DISCRETE
        n, A = spec.num_agents, spec.num_actions
        self.args = SimpleNamespace(
            n_agents=n, n_actions=A, hidden_dim=D["gru"], use_rnn=True, agent="rnn",
            agent_output_type="pi_logits", action_selector="soft_policies", mask_before_softmax=True,
            obs_agent_id=False, obs_last_action=False, mixer="mix", mixing_embed_dim=D["mixer"],
            dropout=D["dropout"], alpha=D["alpha"], name="MAFIS", lr=D["lr"], grad_norm_clip=D["grad_clip"],
            learner_log_interval=10**12, div="tot", gamma=0.99, state_shape=spec.state_size,
            obs_shape=spec.obs_size, use_cuda=device != "cpu", batch_size=D["batch"], epoch=1,
            device=device,
        )
        self.scheme = {  # run.py 104-119 (common reward)
            "state": {"vshape": spec.state_size},
            "obs": {"vshape": spec.obs_size, "group": "agents"},
            "actions": {"vshape": (1,), "group": "agents", "dtype": torch.long},
            "avail_actions": {"vshape": (A,), "group": "agents", "dtype": torch.int},
            "reward": {"vshape": (1,)},
            "terminated": {"vshape": (1,), "dtype": torch.uint8},
        }
        self.groups = {"agents": n}
        self.preprocess = {"actions": ("actions_onehot", [OneHot(out_dim=A)])}
        self.ReplayBuffer = ReplayBuffer
        self.mac = mac_registry["basic_mac"](self.scheme, self.groups, self.args)
        logger = SimpleNamespace(log_stat=lambda *a, **k: None)
        self.learner = learner_registry["iq_learner"](self.mac, self.scheme, logger, self.args)
        if device != "cpu":
            self.learner.cuda()  # run.py 174-175
        self.n, self.A, self.t_env, self.dev = n, A, 0, device

    def set_data(self, demos):
        """Our episodes in their layout (their runner's MPE episode: T + 1 slots, all filled,
        terminated = 1 at the last step, the time limit included)."""
        torch = self.torch
        E, T = np.shape(demos.mask)
        buf = self.ReplayBuffer(self.scheme, self.groups, E, T + 1, preprocess=self.preprocess, device="cpu")
        td = buf.data.transition_data
        td["obs"].copy_(torch.from_numpy(np.asarray(demos.obs, np.float32)))
        td["state"].copy_(torch.from_numpy(np.asarray(demos.global_state, np.float32)))
        act = np.zeros((E, T + 1, self.n, 1), np.int64)
        act[:, :T, :, 0] = np.asarray(demos.actions)
        td["actions"].copy_(torch.from_numpy(act))
        av = np.ones((E, T + 1, self.n, self.A), np.int32) if demos.avail_actions is None else np.asarray(demos.avail_actions, np.int32)
        td["avail_actions"].copy_(torch.from_numpy(av))
        mask = np.asarray(demos.mask, bool)
        last = mask & ~np.concatenate([mask[:, 1:], np.zeros((E, 1), bool)], axis=1)
        term = np.zeros((E, T + 1, 1), np.uint8)
        term[:, :T, 0] = (last | np.asarray(demos.terminated, bool)).astype(np.uint8)
        td["terminated"].copy_(torch.from_numpy(term))
        rew = np.zeros((E, T + 1, 1), np.float32)
        rew[:, :T, 0] = np.asarray(demos.rewards).mean(-1)
        td["reward"].copy_(torch.from_numpy(rew))
        filled = np.zeros((E, T + 1, 1), np.int64)
        filled[:, : T + 1, 0] = np.concatenate([mask, mask[:, -1:]], axis=1)
        td["filled"].copy_(torch.from_numpy(filled))
        buf.episodes_in_buffer = E
        self.buffer = buf

    def update(self):
        b = self.buffer.sample(self.args.batch_size)  # run.py 231-238
        b = b[:, : b.max_t_filled()]
        if b.device != self.dev:
            b.to(self.dev)
        self.learner.train(b, self.t_env, 0)
        self.t_env += int(self.args.batch_size * b.max_seq_length)
        return 0.0

    def act(self, obs, avail, h, first, greedy: bool):
        """obs f32[E, n, o], avail [E, n, A], h f32[E, n, H], first bool[E] -> (h', actions i32[E, n])."""
        torch = self.torch
        E = obs.shape[0]
        with torch.no_grad():
            hh = torch.from_numpy(np.where(np.asarray(first)[:, None, None], 0.0, h).astype(np.float32)).to(self.dev)
            x = torch.from_numpy(np.array(obs, np.float32)).reshape(E * self.n, -1).to(self.dev)
            logits, h_new = self.mac.agent(x, hh)  # BasicMAC.forward (basic_controller.py 29-43)
            av = torch.from_numpy(np.array(avail, np.int32)).reshape(E * self.n, -1).to(self.dev)
            logits[av == 0] = -1e10
            p = torch.nn.functional.softmax(logits, dim=-1)
            a = p.argmax(-1) if greedy else torch.distributions.Categorical(p).sample()
        return (h_new.reshape(E, self.n, -1).cpu().numpy().astype(np.float32),
                a.reshape(E, self.n).cpu().numpy().astype(np.int32))

    def state_dict(self):
        return {"agent": self.mac.agent.state_dict(), "mixer": self.learner.mixer.state_dict(),
                "opt": self.learner.optimiser.state_dict(), "t_env": self.t_env}

    def load_state_dict(self, d):
        self.mac.agent.load_state_dict(d["agent"])
        self.learner.mixer.load_state_dict(d["mixer"])
        self.learner.optimiser.load_state_dict(d["opt"])
        self.t_env = d["t_env"]


# ---- the shared evaluator -------------------------------------------------------------------

_CURRENT: dict = {}  # the authors' policy the compiled rollout calls back into


def _authors_cont_step(params, key, carry, obs, avail, first):
    spec = jax.ShapeDtypeStruct(obs.shape[:-1] + (_CURRENT["act_dim"],), jnp.float32)
    return carry, jax.pure_callback(lambda o: _CURRENT["policy"].act(np.asarray(o)), spec, obs,
                                    vmap_method="broadcast_all")


def _authors_disc_step(greedy, params, key, carry, obs, avail, first):
    out = (jax.ShapeDtypeStruct(carry.shape, jnp.float32), jax.ShapeDtypeStruct(obs.shape[:-1], jnp.int32))

    def cb(o, av, h, f):
        o, av, h, f = map(np.asarray, (o, av, h, f))
        lead = o.shape[:-2]
        E = int(np.prod(lead)) if lead else 1
        h2, a = _CURRENT["policy"].act(o.reshape(E, *o.shape[-2:]), av.reshape(E, *av.shape[-2:]),
                                       h.reshape(E, *h.shape[-2:]), np.broadcast_to(f, lead).reshape(E), greedy)
        return h2.reshape(*lead, *h2.shape[1:]), a.reshape(*lead, a.shape[-1])

    av = avail if avail is not None else jnp.ones(obs.shape[:-1] + (_CURRENT["num_actions"],), bool)
    return jax.pure_callback(cb, out, obs, av, carry, first, vmap_method="broadcast_all")


def _authors_disc_sampled(*a):
    return _authors_disc_step(False, *a)


def _authors_disc_greedy(*a):
    return _authors_disc_step(True, *a)


def eval_key(seed: int, update: int) -> jax.Array:
    """The same evaluation episodes for every implementation at (seed, update)."""
    return jax.random.fold_in(jax.random.key(10_000 + seed), update)


class Evaluator:
    def __init__(self, env, episodes: int):
        self.env, self.episodes, self.fns = env, episodes, {}

    def authors(self, mode: str) -> float:
        from mafis_jax.rollout import make_rollout

        if mode not in self.fns:
            step = {"cont": _authors_cont_step, "sampled": _authors_disc_sampled, "greedy": _authors_disc_greedy}[mode]
            carry = () if mode == "cont" else jnp.zeros((self.env.num_agents, DISCRETE["gru"]), jnp.float32)
            self.fns[mode] = make_rollout(self.env, step, carry, self.episodes, record=False)
        return self.fns[mode]

    def run_authors(self, mode, seed, update) -> float:
        _, stats = self.authors(mode)(None, eval_key(seed, update))
        return float(np.mean(stats.returns))

    def ours(self, name, algo):
        from mafis_jax.rollout import make_rollout

        if name not in self.fns:
            single = make_rollout(self.env, algo.policy_step, algo.init_carry, self.episodes, record=False)
            self.fns[name] = jax.jit(jax.vmap(lambda p, k: single(p, k)[1].returns))
        return self.fns[name]


# ---- runs --------------------------------------------------------------------------------------


def points(updates: int, every: int) -> list[int]:
    return sorted({0, *range(every, updates + 1, every), updates})


def run_authors(task, env, spec, demos, seed, a, evaluator: Evaluator, ckpt_dir: Path) -> dict:
    torch = import_authors(Path(a.authors))
    discrete = spec.is_discrete
    dev = a.torch_device or ("cuda" if torch.cuda.is_available() else "cpu")
    pol = AuthorsDiscrete(torch, spec, seed, dev) if discrete else AuthorsContinuous(torch, spec, SHAPES[a.shapes], seed, dev)
    pol.set_data(demos)
    _CURRENT.update(policy=pol, act_dim=spec.act_dim, num_actions=spec.num_actions)
    path = ckpt_dir / f"{task.replace('/', '_')}_authors_{a.shapes}_s{seed}.pt"
    done, curves, secs, device = 0, {"sampled": [], "greedy": []} if discrete else {"cont": []}, 0.0, None
    if path.is_file():
        d = torch.load(path, weights_only=False, map_location=dev)
        pol.load_state_dict(d["state"])
        torch.set_rng_state(d["torch_rng"].cpu())  # map_location moved it to dev
        np.random.set_state(d["np_rng"])
        done, curves, secs, device = d["done"], d["curves"], d["seconds"], d.get("device")
        log(f"{task} authors seed {seed}: resumed at {done}")
    for p in points(a.updates, a.eval_every):
        if p < done or (p == done and any(c and c[-1][0] == p for c in curves.values())):
            continue
        t = time.time()
        while done < p:
            pol.update()
            done += 1
        secs += time.time() - t
        device = trained_on(device) if p else device
        for mode in curves:
            curves[mode].append([p, evaluator.run_authors(mode, seed, p)])
        log(f"{task} authors seed {seed} update {p}: " + ", ".join(f"{m} {c[-1][1]:.2f}" for m, c in curves.items()),
            f"({secs / max(done, 1):.3f} s/update)")
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        torch.save({"state": pol.state_dict(), "torch_rng": torch.get_rng_state(), "np_rng": np.random.get_state(),
                    "done": done, "curves": curves, "seconds": secs, "device": device}, path)
        if p < a.updates and a.time_limit_s and time.time() - T0 > a.time_limit_s:
            return None
    row = dict(curve=curves["sampled" if discrete else "cont"], seconds_per_update=secs / max(done, 1), device=device,
               torch=torch.__version__, torch_device=dev)
    if discrete:
        row.update(curve_sampled=curves["sampled"], curve_greedy=curves["greedy"],
                   final_return_greedy=curves["greedy"][-1][1])
    return row


def ours_config(task, spec, impl: str, shapes: str):
    import dataclasses

    from mafis_jax.config import NetworkConfig, SGLDConfig, apply_protocol
    from mafis_jax.presets import load_preset

    preset = load_preset(task)
    cfg = preset.algo
    if not spec.is_discrete:
        s = SHAPES[shapes]
        cfg = dataclasses.replace(
            cfg, batch_size=s["batch"],
            network=dataclasses.replace(cfg.network, critic_hidden=s["hidden"],
                                        mixer_hidden=(64,) if shapes == "reduced" else cfg.network.mixer_hidden),
            sgld=dataclasses.replace(cfg.sgld, num_steps=s["K"], num_samples=s["N"]),
        )
    assert isinstance(cfg.network, NetworkConfig) and isinstance(cfg.sgld, SGLDConfig)
    return apply_protocol(cfg, "authors" if impl == "ours_authors_protocol" else "mafisjax", discrete=spec.is_discrete)


def run_ours(task, env, spec, demos, seeds, impl, a, evaluator: Evaluator, ckpt_dir: Path) -> dict | None:
    """All ``seeds`` of our MAFIS vmapped; curves per seed (both execution rules if discrete)."""
    import dataclasses

    from mafis_jax.presets import make_algo
    from mafis_jax.train import make_train_chunk, split_root

    cfg = ours_config(task, spec, impl, a.shapes)
    algo, cfg = make_algo("mafis", cfg, spec)
    modes = {"own": algo}
    if spec.is_discrete:
        other = "sample" if cfg.discrete_execution == "greedy" else "greedy"
        modes[other] = make_algo("mafis", dataclasses.replace(cfg, discrete_execution=other), spec)[0]
        modes[cfg.discrete_execution] = algo
    data = jax.device_put(demos)
    keys = jax.vmap(split_root)(jax.vmap(jax.random.key)(jnp.asarray(seeds)))
    path = ckpt_dir / f"{task.replace('/', '_')}_{impl}_{a.shapes}_s{'-'.join(map(str, seeds))}.pkl"
    state, done, curves, secs, device = None, 0, {m: [] for m in modes}, 0.0, None
    if path.is_file():
        d = pickle.loads(path.read_bytes())
        state, done, curves, secs = jax.tree.map(jnp.asarray, d["state"]), d["done"], d["curves"], d["seconds"]
        device = d.get("device")
        log(f"{task} {impl}: resumed at {done}")
    else:
        state = jax.jit(jax.vmap(algo.init, in_axes=(0, None)))(keys.init, data)
    chunks: dict = {}
    for p in points(a.updates, a.eval_every):
        if p < done or (p == done and curves["own"] and curves["own"][-1][0] == p):
            continue
        n = p - done
        if n:
            if n not in chunks:
                chunks[n] = jax.jit(jax.vmap(make_train_chunk(algo, n), in_axes=(0, 0, None, None)))
            t = time.time()
            state, _ = chunks[n](state, keys.train, done, data)
            jax.block_until_ready(state)
            secs += time.time() - t
            done = p
            device = trained_on(device)
        params = jax.vmap(algo.policy_params)(state)
        ek = jnp.stack([eval_key(s, p) for s in seeds])
        for m, alg in modes.items():
            r = np.asarray(evaluator.ours(f"{impl}:{m}", alg)(params, ek)).mean(-1)
            curves[m].append([p, r.tolist()])
        log(f"{task} {impl} update {p}: {np.round(curves['own'][-1][1], 2).tolist()} ({secs / max(done, 1):.3f} s/update, {len(seeds)} seeds)")
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps({"state": jax.tree.map(np.asarray, state), "done": done, "curves": curves,
                                       "seconds": secs, "device": device}))
        if p < a.updates and a.time_limit_s and time.time() - T0 > a.time_limit_s:
            return None
    out = {}
    for i, s in enumerate(seeds):
        per = {m: [[u, v[i]] for u, v in c] for m, c in curves.items()}
        row = dict(curve=per["own"], seconds_per_update=secs / max(done, 1) / len(seeds), device=device,
                   algo_config=cfg.to_dict())
        if spec.is_discrete:
            row.update(curve_sampled=per["sample"], curve_greedy=per["greedy"],
                       final_return_greedy=per["greedy"][-1][1], execution=cfg.discrete_execution)
        out[s] = row
    return out


def partial_rows(task: str, impl: str, seeds: list[int], a, device: str) -> list[dict]:
    """Rows of runs stopped before ``--updates`` (their checkpoints under ``--runs-dir``): the
    curve so far, ``updates`` = its last point, ``planned_updates`` = ``--updates``."""
    name = task.replace("/", "_")
    rows = []
    if impl == "authors":
        torch = import_authors(Path(a.authors))
        for s in seeds:
            path = a.runs_dir / f"{name}_authors_{a.shapes}_s{s}.pt"
            if not path.is_file():
                continue
            d = torch.load(path, weights_only=False, map_location="cpu")
            c = d["curves"]
            own = c.get("sampled", c.get("cont"))
            row = dict(curve=own, device=d.get("device") or device, seconds_per_update=d["seconds"] / max(d["done"], 1))
            if "greedy" in c:
                row.update(curve_sampled=c["sampled"], curve_greedy=c["greedy"], final_return_greedy=c["greedy"][-1][1])
            rows.append((s, row))
    else:
        path = a.runs_dir / f"{name}_{impl}_{a.shapes}_s{'-'.join(map(str, seeds))}.pkl"
        if path.is_file():
            d = pickle.loads(path.read_bytes())
            curves = d["curves"]
            for i, s in enumerate(seeds):
                per = {m: [[u, v[i]] for u, v in c] for m, c in curves.items()}
                row = dict(curve=per["own"], device=d.get("device") or device,
                           seconds_per_update=d["seconds"] / max(d["done"], 1) / len(seeds))
                if "greedy" in per:
                    row.update(curve_sampled=per["sample"], curve_greedy=per["greedy"],
                               final_return_greedy=per["greedy"][-1][1])
                rows.append((s, row))
    return [dict(task=task, implementation=impl, seed=s, updates=r["curve"][-1][0], planned_updates=a.updates,
                 partial=r["curve"][-1][0] < a.updates, shapes=a.shapes, eval_episodes=a.eval_episodes, final_return=r["curve"][-1][1],
                 **r) for s, r in rows if r["curve"]]


# ---- plot --------------------------------------------------------------------------------------


def plot(task: str, rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mafis_jax.plotting import seeds_label

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    colors = {"authors": "tab:red", "ours_authors_protocol": "tab:blue", "ours_default": "tab:green"}
    for impl in IMPLS:
        rs = [r for r in rows if r["task"] == task and r["implementation"] == impl]
        if not rs:
            continue
        for key, style in (("curve", "-"),) + ((("curve_greedy", ":"),) if "curve_greedy" in rs[0] else ()):
            longest = max(rs, key=lambda r: len(r[key]))  # seeds with shorter curves are left out
            xs = np.array([u for u, _ in longest[key]])
            kept = [r for r in rs if len(r[key]) == len(xs)]
            ys = np.array([[v for _, v in r[key]] for r in kept])
            m, sd = ys.mean(0), ys.std(0)
            lab = f"{impl} ({'greedy' if key == 'curve_greedy' else rs[0].get('execution_label', 'own rule')}, {seeds_label(len(ys))})"
            stopped = [r for r in kept if r.get("partial")]
            if stopped:
                lab += f", stopped at {xs[-1]} of {stopped[0]['planned_updates']} updates"
            ax.plot(xs, m, style, marker="o", ms=3, color=colors[impl], label=lab)
            if key == "curve":
                ax.fill_between(xs, m - sd, m + sd, color=colors[impl], alpha=0.15)
    ax.set_xlabel("updates")
    ax.set_ylabel("evaluation return (our env)")
    ax.set_title(f"{task}: authors' code vs ours, same data and evaluator")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


# ---- main --------------------------------------------------------------------------------------


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--authors", default="third_party/mafis_authors", help="copy of LAMDA-RL/MAFIS (git-ignored)")
    p.add_argument("--tasks", nargs="+", default=["mpe/simple_spread"])
    p.add_argument("--impls", nargs="+", default=list(IMPLS), choices=IMPLS)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--updates", type=int, default=1000)
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--shapes", choices=tuple(SHAPES), default="reduced")
    p.add_argument("--data-dir", type=Path, default=REPO / "experiments" / "data")
    p.add_argument("--out", type=Path, default=RESULTS / "fidelity_authors.json")
    p.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "fidelity")
    p.add_argument("--torch-device", default=None, help="the authors' learners' device (default: cuda if torch sees one)")
    p.add_argument("--collect-partial", action="store_true",
                   help="no training: add rows of runs stopped early (their checkpoints), marked partial")
    p.add_argument("--time-limit-s", type=float, default=None, help="stop (resumably) after the curve point past this")
    a = p.parse_args(argv)

    from envs import make
    from mafis_jax.data import load_demonstrations_with_meta
    from mafis_jax.hardware import device_name
    from mafis_jax.types import EnvSpec

    rows = load_rows(a.out)
    meta = {"script": "experiments/fidelity_authors.py", "device": device_name(),
            "authors_commit": (Path(a.authors) / "COMMIT").read_text().strip() if (Path(a.authors) / "COMMIT").is_file() else None,
            "eval_episodes": a.eval_episodes}
    for task in a.tasks:
        env = make(task, **env_options(task))
        spec = EnvSpec.from_env(env)
        demos, _ = load_demonstrations_with_meta(a.data_dir / f"{task.replace('/', '_')}.h5", env)
        evaluator = Evaluator(env, a.eval_episodes)
        if a.collect_partial:
            for impl in a.impls:
                new = partial_rows(task, impl, list(range(a.seeds)), a, meta["device"])
                keys = {(r["task"], r["implementation"], r["seed"]) for r in new}
                rows = [r for r in rows if not (r.get("partial") and (r["task"], r["implementation"], r["seed"]) in keys)]
                rows += [r for r in new if (task, impl, r["seed"], r["updates"], a.shapes) not in {row_key(x) for x in rows}]
            save_rows(a.out, rows, meta)
            plot(task, rows, a.out.parent / f"fidelity_authors_{task.replace('/', '_')}.png")
            continue
        have = {row_key(r) for r in rows}
        for impl in a.impls:
            todo = [s for s in range(a.seeds) if (task, impl, s, a.updates, a.shapes) not in have]
            if not todo:
                continue
            results = {}
            try:
                if impl == "authors":
                    for s in todo:
                        r = run_authors(task, env, spec, demos, s, a, evaluator, a.runs_dir)
                        if r is None:
                            break
                        results[s] = r
                else:
                    results = run_ours(task, env, spec, demos, todo, impl, a, evaluator, a.runs_dir) or {}
            except Exception:  # noqa: BLE001 -- one implementation failing must not cost the others' rows
                import traceback

                traceback.print_exc()
                log(f"{task} {impl}: failed (traceback above); continuing with the next implementation")
            for s, r in results.items():  # a finished run supersedes this seed's earlier rows
                rows = [x for x in rows if (x["task"], x["implementation"], x["seed"], x["shapes"]) != (task, impl, s, a.shapes)]
                rows.append(dict(task=task, implementation=impl, seed=s, updates=a.updates, shapes=a.shapes,
                                 eval_episodes=a.eval_episodes, final_return=r["curve"][-1][1],
                                 **{**r, "device": r.get("device") or meta["device"]}))
            save_rows(a.out, rows, meta)
            if a.time_limit_s and time.time() - T0 > a.time_limit_s:
                log("time limit: stopping; rerun to resume")
                return 0
        plot(task, rows, a.out.parent / f"fidelity_authors_{task.replace('/', '_')}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
