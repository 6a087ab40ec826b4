"""K Langevin steps on the ReLU-MLP critic, fused: explicit energy gradient and a Pallas kernel.

The continuous MAFIS update spends almost all of its time in the sampler: for every
(state, agent, sample) row, K steps of grad_a [c * Q(o, a)] through the critic MLP.
This module computes that gradient by hand (the backward pass of the MLP with respect
to its action input only: Q itself and the parameter gradients are never formed) and
runs the K steps either

* ``"xla"``: as :func:`mafis_jax.sgld.langevin` with this gradient (a ``lax.scan``; XLA
  writes the (rows, H) activations to memory at every step),
* ``"pallas"``: as one Pallas (Triton) kernel per block of rows that keeps the
  activations on chip for all K steps: per update it reads each row's observation
  embedding, weight and noise once and writes the final actions once, or
* ``"pallas_steps"`` (2-layer critic): as a ``lax.scan`` of two Pallas GEMM kernels per
  step, the elementwise work fused into the products' prologues and epilogues: a forward
  kernel writes dz = 1[z_2 > 0] c w_out, a backward kernel reads it and writes the stepped
  actions, so one step moves four (rows, H) bf16 arrays (e twice, dz twice) instead of about ten.

The update is bound by this memory traffic (see experiments/bench_update.py and
experiments/tune_sampler.py).

All three follow the same step as :func:`mafis_jax.sgld.langevin`, with the same noise
stream (``split(key, K)``, one ``normal`` per step), so for one key they agree to
floating-point rounding.

Critic (see :class:`mafis_jax.networks.ContinuousCritic`): with the observation half of
the first layer precomputed per (state, agent) as ``e`` (bias included),

    z_1 = e + a W_a,   h_l = relu(z_l),   z_{l+1} = h_l W_l + b_l,   Q = h_L w_out + b_out

and the energy c * Q (c = k_i(s) / alpha per row). Its action gradient is

    dz_L = 1[z_L > 0] * (c w_out),   dz_l = 1[z_l > 0] * (dz_{l+1} W_l^T),   g = dz_1 W_a^T.

Matmul precision (``precision``): "float32" (exact fp32 products), "tf32" (TensorFloat-32
tensor cores on GPU; fp32 elsewhere), "bfloat16" (operands rounded to bf16, fp32
accumulation and fp32 results) or "bfloat16_out" (as "bfloat16", with each product's result
rounded to bf16 as well: under XLA every step writes its (rows, H) products to memory and reads
them back, and bf16 halves that traffic; the Pallas kernel keeps them on chip and runs
"bfloat16") — for the sampler's matmuls only; tests/test_precision.py bounds their effect.
"""

from __future__ import annotations

import functools
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from mafis_jax import sgld
from mafis_jax.config import SGLD_IMPLEMENTATIONS, SGLD_PRECISIONS, SGLDConfig

__all__ = [
    "MLPWeights", "energy_grad", "kernel_options", "langevin_mlp", "pallas_supported", "resolve_implementation",
    "resolve_precision",
]

Precision = Literal["float32", "tf32", "bfloat16", "bfloat16_out"]


@struct.dataclass
class MLPWeights:
    """The critic above its observation half: action input layer, hidden layers, output."""

    act_in: jax.Array  # f32[d, H0]
    hidden_w: tuple[jax.Array, ...]  # f32[H_{l-1}, H_l] for l = 1 .. L-1
    hidden_b: tuple[jax.Array, ...]  # f32[H_l]
    out: jax.Array  # f32[H_{L-1}] (the output bias does not enter the gradient)

    @property
    def act_dim(self) -> int:
        return self.act_in.shape[0]

    def cast(self, dtype) -> MLPWeights:
        """The matrices in ``dtype`` (vectors stay f32)."""
        return self.replace(hidden_w=tuple(w.astype(dtype) for w in self.hidden_w))


def _matmul_dtype(precision: Precision):
    return jnp.bfloat16 if precision in ("bfloat16", "bfloat16_out") else jnp.float32


def _result_dtype(precision: Precision):
    return jnp.bfloat16 if precision == "bfloat16_out" else jnp.float32


def _lax_precision(precision: Precision):
    return {
        "float32": jax.lax.Precision.HIGHEST,
        "tf32": jax.lax.Precision.HIGH,
        "bfloat16": jax.lax.Precision.DEFAULT,
        "bfloat16_out": jax.lax.Precision.DEFAULT,
    }[precision]


def _grad_columns(cols, e, c, act_in_rows, hidden_w, hidden_b, out, precision: Precision, stacked: bool = False):
    """The energy gradient on columns: cols = d arrays f32[...]; returns d arrays f32[...].

    Written with elementwise ops, row reductions and 2-D-or-more ``jnp.dot`` only, so the
    same code runs under XLA and inside the Pallas (Triton) kernel. ``act_in_rows`` is the
    list of W_a's d rows (f32[H0] each). ``stacked`` (XLA only): the last layer's d reductions
    as one reduction over a (..., d, H0) product, returned as one f32[..., d] array; XLA fuses
    the d separate ones into two passes over the (rows, H0) gradient (see experiments/README).
    """
    dt = _matmul_dtype(precision)
    rt = _result_dtype(precision)
    prec = _lax_precision(precision)

    def first_layer():  # z_1 = e + a W_a (d = action dim, small: d FMAs per entry)
        z = e
        for j, a_j in enumerate(cols):
            z = z + a_j[..., None] * act_in_rows[j]
        return z

    z = first_layer()
    masks = []  # 1[z_l > 0] for l = 2 .. L; z_1's is recomputed below (fewer live tiles on chip)
    for w, b in zip(hidden_w, hidden_b, strict=True):
        h = jnp.maximum(z, 0.0).astype(dt)
        z = jnp.dot(h, w, precision=prec, preferred_element_type=rt) + b
        masks.append(z > 0)
    if not hidden_w:
        return [jnp.sum(jnp.where(z > 0, c[..., None] * out * w_j, 0.0), axis=-1) for w_j in act_in_rows]
    dz = jnp.where(masks[-1], c[..., None] * out, 0.0)
    for i in range(len(hidden_w) - 1, -1, -1):
        dh = jnp.dot(dz.astype(dt), hidden_w[i].T, precision=prec, preferred_element_type=rt)
        dz = jnp.where(first_layer() > 0 if i == 0 else masks[i - 1], dh.astype(jnp.float32), 0.0)
    if stacked:
        return jnp.sum(dz[..., None, :] * jnp.stack(act_in_rows), axis=-1)
    return [jnp.sum(dz * w_j, axis=-1) for w_j in act_in_rows]


def _grad_columns_fused_top(cols, e, c, act_in_rows, w_chunk, b_chunk, out_chunk, num_chunks: int,
                            precision: Precision):
    """:func:`_grad_columns` for a 2-layer MLP with the top layer fused by column chunks.

    z_2 = h_1 W + b splits into column blocks, and each block's backward contribution
    dh_1 += (1[z_2 > 0] c w_out)[:, block] W[:, block]^T needs only that block: so the
    forward and backward of the top layer run block by block (the chunk accessors return
    W[:, block] f32[H0, C], b[block], w_out[block]) and no (rows, H1) tile is ever formed.
    Both products read the same block of W: the backward one contracts its column axis
    (``dz @ W[:, block]^T`` as a ``dot_general``), so one copy of each block serves both.
    How many copies stay on chip is the compiler's choice: with every block hoisted out of the
    K loop, the Triton of jaxlib 0.11.2 on an H100 asked for 256 KB of shared memory, twice
    W's 128 KB in bf16 (``stream`` keeps the blocks in the loop).
    """
    dt = _matmul_dtype(precision)
    prec = _lax_precision(precision)
    z = e  # z_1 = e + a W_a
    for j, a_j in enumerate(cols):
        z = z + a_j[..., None] * act_in_rows[j]
    h = jnp.maximum(z, 0.0).astype(dt)
    dh = None
    for i in range(num_chunks):
        z = jnp.dot(h, w_chunk(i), precision=prec, preferred_element_type=jnp.float32) + b_chunk(i)
        dz = jnp.where(z > 0, c[..., None] * out_chunk(i), 0.0).astype(dt)
        part = jax.lax.dot_general(dz, w_chunk(i), (((dz.ndim - 1,), (1,)), ((), ())), precision=prec,
                                   preferred_element_type=jnp.float32)
        dh = part if dh is None else dh + part
    dz = jnp.where(h > 0, dh, 0.0)  # h = relu(z_1), rounded: positive where z_1 is (bf16 keeps fp32's range)
    return [jnp.sum(dz * w_j, axis=-1) for w_j in act_in_rows]


def energy_grad(
    actions: jax.Array, embed: jax.Array, weight: jax.Array, w: MLPWeights, precision: Precision = "float32"
) -> jax.Array:
    """grad_a [c * Q(e, a)] for actions f32[..., d], embed f32[..., H0], weight c f32[...] -> f32[..., d].

    ``embed`` and ``weight`` broadcast against ``actions``' leading axes (e.g. one embedding
    per state for all of its samples).
    """
    d = w.act_dim
    precision = resolve_precision(precision)
    rows = [w.act_in[j] for j in range(d)]
    ww = w.cast(_matmul_dtype(precision))
    g = _grad_columns([actions[..., j] for j in range(d)], embed, weight, rows, ww.hidden_w, ww.hidden_b, w.out, precision)
    return jnp.stack(g, axis=-1)


# ---- Pallas kernel ----------------------------------------------------------------------


def _pow2(x: int) -> bool:
    return x >= 16 and (x & (x - 1)) == 0


def pallas_supported(w: MLPWeights | tuple[int, ...]) -> bool:
    """The Triton kernel needs power-of-two hidden widths >= 16 (shapes of its tiles)."""
    widths = w if isinstance(w, tuple) else (w.act_in.shape[1], *(x.shape[1] for x in w.hidden_w))
    return all(_pow2(h) for h in widths)


def resolve_precision(precision: str) -> Precision:
    """"auto" -> "bfloat16_out" on a GPU backend, else "float32".

    On one H200 (experiments/results/bench_update_h200.json, Ant paper shapes) bf16 products
    made the lax.scan update 11.7 ms against 13.5 ms with fp32 products, at the same distance
    from the all-fp32 update (loss 1.5e-4, gradient 4.2e-3 relative).
    """
    if precision not in SGLD_PRECISIONS:
        raise ValueError(f"SGLD precision must be {'|'.join(SGLD_PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bfloat16_out" if jax.default_backend() == "gpu" else "float32"
    return precision


def resolve_implementation(implementation: str) -> str:
    """"auto" -> "xla" (the K steps as a ``lax.scan``); the Pallas ones only when asked for.

    Measured side by side at the Ant paper shapes: on one H100 (experiments/results/
    bench_update.json) the lax.scan in bfloat16 took 16.4 ms per update and the best fused
    kernel ("pallas") 25.6 ms; on one H200 (bench_update_h200.json) the lax.scan with bf16
    products took 11.7 ms and the best streaming fused-top-layer kernel 25.8 ms. "pallas_steps"
    is faster than the lax.scan on one H100 (bench_update_h100_pallas_steps.json: 12.5 against
    14.2 ms with its best tiling) but has not been timed in the online loop or on an H200, so it
    is not the default yet. The kernels check their own width requirement (``pallas_supported``).
    """
    if implementation not in SGLD_IMPLEMENTATIONS:
        raise ValueError(f"SGLD implementation must be {'|'.join(SGLD_IMPLEMENTATIONS)}, got {implementation!r}")
    if implementation == "auto":
        return "xla"
    return implementation


def _kernel(hp_ref, e_ref, c_ref, a_ref, noise_ref, eta_ref, wa_ref, *refs, cfg: SGLDConfig, d: int,
            num_hidden: int, precision: Precision, chunk: int, stream: bool):
    from jax.experimental import pallas as pl

    w_refs, b_refs = refs[:num_hidden], refs[num_hidden:2 * num_hidden]
    wo_ref, out_ref = refs[2 * num_hidden], refs[2 * num_hidden + 1]
    eps, sigma, delta = hp_ref[0], hp_ref[1], hp_ref[2]
    # hp[3] holds 0. As an integer read from memory it is a zero the compiler cannot fold:
    # ``zero * k`` makes a load's address depend on the step k, so the load stays in the loop.
    zero = hp_ref[3].astype(jnp.int32)
    e = e_ref[...]
    c = c_ref[...]

    def body(k, cols):
        rows = [wa_ref[j, :] for j in range(d)]
        if chunk:  # one hidden matrix, fused forward/backward by column blocks
            H1 = w_refs[0].shape[1]
            blk = lambda i: slice(i * chunk, (i + 1) * chunk)
            if stream:  # re-read W's block at every step (from L2) rather than hold all of W on chip
                w_blk = lambda i: w_refs[0][:, pl.ds(i * chunk + zero * k, chunk)]
            else:
                w_blk = lambda i: w_refs[0][:, blk(i)]
            g = _grad_columns_fused_top(
                list(cols), e, c, rows,
                w_blk, lambda i: b_refs[0][blk(i)], lambda i: wo_ref[blk(i)], H1 // chunk, precision,
            )
        else:
            ws = [r[...] for r in w_refs]
            bs = [r[...] for r in b_refs]
            g = _grad_columns(list(cols), e, c, rows, ws, bs, wo_ref[...], precision)
        eta = eta_ref[k]
        return tuple(sgld.step(cols[j], g[j], noise_ref[k, j, :], eta, eps, sigma, delta, cfg) for j in range(d))

    cols = jax.lax.fori_loop(0, cfg.num_steps, body, tuple(a_ref[j, :] for j in range(d)))
    for j in range(d):
        out_ref[j, :] = cols[j]


def _next_pow2(x: int) -> int:
    return 1 << max(0, int(x - 1).bit_length())


@functools.partial(
    jax.jit,
    static_argnames=("cfg", "precision", "block_rows", "num_warps", "num_stages", "interpret", "chunk", "stream"),
)
def _pallas_langevin(hp, e_rows, c_rows, a_rows, noise, w: MLPWeights, *, cfg: SGLDConfig, precision: Precision,
                     block_rows: int, num_warps: int, num_stages: int, interpret: bool, chunk: int = 0,
                     stream: bool = False):
    """Rows layout: e_rows f32[R, H0], c_rows f32[R], a_rows f32[R, d], noise f32[K, R, d] -> f32[R, d]."""
    from jax.experimental import pallas as pl

    R, d = a_rows.shape
    H0 = e_rows.shape[1]
    K = cfg.num_steps
    Kp = _next_pow2(K)
    R_pad = -(-R // block_rows) * block_rows
    pad = R_pad - R
    # Transposed (d, rows) layouts: each action coordinate is a contiguous row vector.
    a_t = jnp.pad(a_rows.T, ((0, 0), (0, pad)))
    noise_t = jnp.pad(jnp.swapaxes(noise, 1, 2), ((0, Kp - K), (0, 0), (0, pad)))
    e_p = jnp.pad(e_rows, ((0, pad), (0, 0)))
    c_p = jnp.pad(c_rows, (0, pad))
    etas = jnp.pad(jnp.asarray(sgld.step_sizes(cfg)), (0, Kp - K))
    ww = w.cast(_matmul_dtype(precision))
    num_hidden = len(ww.hidden_w)
    if chunk and (num_hidden != 1 or ww.hidden_w[0].shape[1] % chunk or not _pow2(chunk)):
        chunk = 0  # the fused top layer covers the 2-layer critic only
    full = lambda x: pl.BlockSpec(x.shape, lambda i, _n=x.ndim: (0,) * _n)
    in_specs = [
        full(hp),
        pl.BlockSpec((block_rows, H0), lambda i: (i, 0)),
        pl.BlockSpec((block_rows,), lambda i: (i,)),
        pl.BlockSpec((d, block_rows), lambda i: (0, i)),
        pl.BlockSpec((Kp, d, block_rows), lambda i: (0, 0, i)),
        full(etas),
        full(ww.act_in),
        *[full(x) for x in ww.hidden_w],
        *[full(x) for x in ww.hidden_b],
        full(ww.out),
    ]
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu

        kwargs["compiler_params"] = plgpu.CompilerParams(num_warps=num_warps, num_stages=num_stages)
    out = pl.pallas_call(
        functools.partial(_kernel, cfg=cfg, d=d, num_hidden=num_hidden, precision=precision, chunk=chunk,
                          stream=stream),
        out_shape=jax.ShapeDtypeStruct((d, R_pad), jnp.float32),
        grid=(R_pad // block_rows,),
        in_specs=in_specs,
        out_specs=pl.BlockSpec((d, block_rows), lambda i: (0, i)),
        interpret=interpret,
        name="fused_langevin_mlp",
        **kwargs,
    )(hp, e_p, c_p, a_t, noise_t, etas, ww.act_in, *ww.hidden_w, *ww.hidden_b, ww.out)
    return out[:, :R].T


# ---- Pallas, one pair of GEMM kernels per step ---------------------------------------------
#
# The actions travel as (rows, D) tiles, D = the action dim padded to 16 with zero columns (a
# tensor-core operand's smallest width), so that the two action-sized products run as small
# dots: z_1 = e + a W_a (K = D) and g = dh W_a^T (N = D). The padding columns stay zero: their
# W_a rows and noise are zero, so their gradient and step are zero.


def _small_precision(precision: Precision):
    """The action-sized products: exact fp32 for "float32", TF32 otherwise (finer than bf16)."""
    return jax.lax.Precision.HIGHEST if precision == "float32" else jax.lax.Precision.HIGH


def _first_layer(e_ref, a, wa_ref, cols, precision: Precision):
    """z_1 = e + a W_a on one block: e_ref (BM, H0) at columns ``cols``, a f32[BM, D], wa_ref (D, H0)."""
    return e_ref[:, cols].astype(jnp.float32) + jnp.dot(
        a, wa_ref[:, cols], precision=_small_precision(precision), preferred_element_type=jnp.float32)


def _forward_kernel(e_ref, c_ref, a_ref, wa_ref, w_ref, b_ref, wo_ref, dz_ref, *, block_k: int,
                    precision: Precision):
    """dz = 1[h W + b > 0] * (c w_out) on one (row block, column block), h = relu(e + a W_a).

    The product runs over the first layer's columns in blocks of ``block_k`` (a loop that Triton
    pipelines with ``num_stages``): each block of h is formed from its block of e, then multiplied.
    """
    from jax.experimental import pallas as pl

    dt, prec = _matmul_dtype(precision), _lax_precision(precision)
    a = a_ref[...]

    def body(k, acc):
        cols = pl.ds(k * block_k, block_k)
        h = jnp.maximum(_first_layer(e_ref, a, wa_ref, cols, precision), 0.0).astype(dt)
        return acc + jnp.dot(h, w_ref[cols, :], precision=prec, preferred_element_type=jnp.float32)

    acc = jnp.zeros(dz_ref.shape, jnp.float32)
    z = jax.lax.fori_loop(0, e_ref.shape[1] // block_k, body, acc) + b_ref[...]
    dz_ref[...] = jnp.where(z > 0, c_ref[...][:, None] * wo_ref[...][None, :], 0.0).astype(dz_ref.dtype)


def _backward_step_kernel(hp_ref, dz_ref, e_ref, a_ref, noise_ref, wa_ref, wat_ref, wt_ref, out_ref, *,
                          cfg: SGLDConfig, chunk: int, block_k: int, precision: Precision):
    """g = (1[z_1 > 0] * (dz W^T)) W_a^T, then one Langevin step of the block's actions.

    ``wt_ref`` holds W^T (H1, H0), ``wat_ref`` W_a^T (H0, D). The first layer's columns go in
    blocks of ``chunk``: each block's dh = dz W^T[:, block] (over H1 in blocks of ``block_k``) is
    masked and multiplied onto W_a^T[block] at once, so only a (BM, chunk) accumulator is live.
    """
    from jax.experimental import pallas as pl

    prec, small = _lax_precision(precision), _small_precision(precision)
    eps, sigma, delta, eta = hp_ref[0], hp_ref[1], hp_ref[2], hp_ref[3]
    H1, H0 = wt_ref.shape
    a = a_ref[...]
    g = jnp.zeros(a.shape, jnp.float32)
    for i in range(H0 // chunk):
        out_cols = pl.ds(i * chunk, chunk)

        def body(k, acc, out_cols=out_cols):
            rows = pl.ds(k * block_k, block_k)
            return acc + jnp.dot(dz_ref[:, rows], wt_ref[rows, out_cols], precision=prec,
                                 preferred_element_type=jnp.float32)

        dh = jax.lax.fori_loop(0, H1 // block_k, body, jnp.zeros((a.shape[0], chunk), jnp.float32))
        dh = jnp.where(_first_layer(e_ref, a, wa_ref, out_cols, precision) > 0, dh, 0.0)
        g = g + jnp.dot(dh, wat_ref[out_cols, :], precision=small, preferred_element_type=jnp.float32)
    out_ref[...] = sgld.step(a, g, noise_ref[...], eta, eps, sigma, delta, cfg)


@functools.partial(
    jax.jit,
    static_argnames=("shape", "cfg", "precision", "block_rows", "block_cols", "block_k", "chunk", "num_warps",
                     "num_stages", "interpret"),
)
def _pallas_steps(key, hp, e_rows, c_rows, a_rows, w: MLPWeights, *, shape: tuple[int, ...], cfg: SGLDConfig,
                  precision: Precision, block_rows: int, block_cols: int, block_k: int, chunk: int, num_warps: int,
                  num_stages: int, interpret: bool):
    """K steps, each one forward and one backward-and-step kernel; the loop is a ``lax.scan``.

    Rows layout: e_rows f32[R, H0], c_rows f32[R], a_rows f32[R, d] -> f32[R, d]; ``shape`` is the
    actions' shape (B, N, n, d), from which each step's noise is drawn as :func:`sgld.langevin`
    draws it; hp = (eps, sigma, delta, _), its last slot replaced by each step's eta. Tiling: ``block_rows`` rows per program; the forward
    kernel's output columns in blocks of ``block_cols``; the backward kernel's in blocks of
    ``chunk``; both products' contraction in blocks of ``block_k`` (each capped at its width).
    """
    from jax.experimental import pallas as pl

    R, d = a_rows.shape
    H0, H1 = w.hidden_w[0].shape
    D = max(16, _next_pow2(d))
    block_cols, chunk = min(block_cols or H1, H1), min(chunk or H0, H0)
    bk_fwd, bk_bwd = min(block_k or H0, H0), min(block_k or H1, H1)
    R_pad = -(-R // block_rows) * block_rows
    pad = ((0, R_pad - R), (0, D - d))
    dt = _matmul_dtype(precision)
    ww = w.cast(dt)
    wt = ww.hidden_w[0].T
    wa = jnp.pad(w.act_in, ((0, D - d), (0, 0)))  # f32[D, H0]
    wat = wa.T
    e_p = jnp.pad(e_rows, pad[:1] + ((0, 0),)).astype(dt)  # read by both kernels at every step
    c_p = jnp.pad(c_rows, pad[:1])
    a_p = jnp.pad(a_rows, pad)
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as plgpu

        kwargs["compiler_params"] = plgpu.CompilerParams(num_warps=num_warps, num_stages=num_stages)
    whole = lambda x: pl.BlockSpec(x.shape, lambda *_, _n=x.ndim: (0,) * _n)
    forward = pl.pallas_call(
        functools.partial(_forward_kernel, block_k=bk_fwd, precision=precision),
        out_shape=jax.ShapeDtypeStruct((R_pad, H1), dt),
        grid=(R_pad // block_rows, H1 // block_cols),
        in_specs=[pl.BlockSpec((block_rows, H0), lambda i, j: (i, 0)), pl.BlockSpec((block_rows,), lambda i, j: (i,)),
                  pl.BlockSpec((block_rows, D), lambda i, j: (i, 0)), whole(wa),
                  pl.BlockSpec((H0, block_cols), lambda i, j: (0, j)), pl.BlockSpec((block_cols,), lambda i, j: (j,)),
                  pl.BlockSpec((block_cols,), lambda i, j: (j,))],
        out_specs=pl.BlockSpec((block_rows, block_cols), lambda i, j: (i, j)),
        interpret=interpret, name="langevin_forward", **kwargs,
    )
    act = pl.BlockSpec((block_rows, D), lambda i: (i, 0))
    backward = pl.pallas_call(
        functools.partial(_backward_step_kernel, cfg=cfg, chunk=chunk, block_k=bk_bwd, precision=precision),
        out_shape=jax.ShapeDtypeStruct((R_pad, D), jnp.float32),
        grid=(R_pad // block_rows,),
        in_specs=[pl.BlockSpec((4,), lambda i: (0,)), pl.BlockSpec((block_rows, H1), lambda i: (i, 0)),
                  pl.BlockSpec((block_rows, H0), lambda i: (i, 0)), act, act, whole(wa), whole(wat), whole(wt)],
        out_specs=act,
        interpret=interpret, name="langevin_backward_step", **kwargs,
    )

    def body(a_p, xs):
        eta, k = xs
        noise = jnp.pad(jax.random.normal(k, shape, jnp.float32).reshape(R, d), pad)
        dz = forward(e_p, c_p, a_p, wa, ww.hidden_w[0], ww.hidden_b[0], ww.out)
        a_p = backward(hp.at[3].set(eta), dz, e_p, a_p, noise, wa, wat, wt)
        return a_p, None

    xs = (jnp.asarray(sgld.step_sizes(cfg)), jax.random.split(key, cfg.num_steps))
    a_p, _ = jax.lax.scan(body, a_p, xs)
    return a_p[:R, :d]


def kernel_options(s: SGLDConfig) -> dict:
    """The :func:`langevin_mlp` keyword arguments that ``s`` sets (implementation, precision, tiling)."""
    return dict(implementation=s.implementation, precision=s.precision, block_rows=s.pallas_block_rows,
                num_warps=s.pallas_num_warps, num_stages=s.pallas_num_stages, chunk=s.pallas_chunk,
                stream=s.pallas_stream, block_cols=s.pallas_block_cols, block_k=s.pallas_block_k)


def langevin_mlp(
    key: jax.Array,
    w: MLPWeights,
    embed: jax.Array,
    weight: jax.Array,
    actions: jax.Array,
    cfg: SGLDConfig,
    *,
    eps: jax.Array | float | None = None,
    sigma: jax.Array | float | None = None,
    delta: jax.Array | float | None = None,
    implementation: str = "xla",
    precision: Precision = "float32",
    block_rows: int = 64,
    num_warps: int = 8,
    num_stages: int = 1,
    chunk: int = 0,
    stream: bool = False,
    block_cols: int = 0,
    block_k: int = 0,
    xla_stacked_reduce: bool = False,
    interpret: bool = False,
) -> jax.Array:
    """K Langevin steps on the energy c * Q(e, a) of the ReLU-MLP critic.

    Args:
        key: PRNG key of the step noise (the same stream as :func:`mafis_jax.sgld.langevin`).
        w: the critic's action half and upper layers (:meth:`Networks.critic_mlp_weights`).
        embed: f32[B, n, H0] observation halves (pre-activation, bias included).
        weight: f32[B, n] energy weights c = k_i(s) / alpha.
        actions: f32[B, N, n, d] starting points (N samples per (state, agent)).
        cfg: the sampler's configuration (K, schedule, clips).
        eps, sigma, delta: override ``cfg``'s values (traced f32[] leaves for sweeps).
        implementation: "xla" (lax.scan), "pallas" (one fused kernel) or "pallas_steps" (two
            GEMM kernels per step); "auto" picks (:func:`resolve_implementation`).
        precision: matmul precision of the gradient ("float32", "tf32", "bfloat16", "bfloat16_out").
        block_rows, num_warps, num_stages: Pallas tiling (rows per program) and Triton options.
        chunk: Pallas, 2-layer critic: fuse the top layer's forward and backward by blocks of
            this many columns (0: whole-layer matmuls). pallas_steps: the backward kernel's
            output column block (0: whole layer).
        stream: Pallas, with ``chunk``: read each column block of the top layer's W from global
            memory (L2) at every step. Otherwise Triton hoists every block out of the K loop
            into shared memory, and with the layouts of both products that asks for more than
            an H100 block's 227 KB at 256 columns.
        block_cols, block_k: pallas_steps: the forward kernel's output column block and both
            kernels' contraction block (0: the whole width).
        xla_stacked_reduce: xla, 2-or-more-layer critic: the last reduction onto the action as
            one (``_grad_columns``'s ``stacked``), a candidate timed by experiments/tune_sampler.py.
        interpret: run the Pallas kernel in interpreter mode (CPU tests).
    Returns:
        f32[B, N, n, d] samples; no gradient flows through them.
    """
    eps = cfg.eps if eps is None else eps
    sigma = cfg.sigma if sigma is None else sigma
    delta = cfg.delta if delta is None else delta
    if actions.ndim != 4 or embed.ndim != 3 or weight.ndim != 2:
        raise ValueError(
            "langevin_mlp: want actions f32[B, N, n, d], embed f32[B, n, H], weight f32[B, n]; got "
            f"{actions.shape}, {embed.shape}, {weight.shape}"
        )
    B, N, n, d = actions.shape
    if embed.shape[:2] != (B, n) or weight.shape != (B, n) or d != w.act_dim:
        raise ValueError(
            f"langevin_mlp: shapes disagree: actions {actions.shape}, embed {embed.shape}, "
            f"weight {weight.shape}, act_in {w.act_in.shape}"
        )
    embed = jax.lax.stop_gradient(embed)
    weight = jax.lax.stop_gradient(weight)
    w = jax.lax.stop_gradient(w)
    widths = (w.act_in.shape[1], *(x.shape[1] for x in w.hidden_w))
    precision = resolve_precision(precision)
    implementation = resolve_implementation(implementation)
    if implementation == "xla":
        e_s, c_s = embed[:, None], weight[:, None]
        ww = w.cast(_matmul_dtype(precision))
        rows = [w.act_in[j] for j in range(d)]

        stacked = xla_stacked_reduce and bool(w.hidden_w)

        def grad_fn(a):
            cols = [a[..., j] for j in range(d)]
            g = _grad_columns(cols, e_s, c_s, rows, ww.hidden_w, ww.hidden_b, w.out, precision, stacked=stacked)
            return g if stacked else jnp.stack(g, -1)

        return sgld.langevin(key, None, actions, cfg, eps=eps, sigma=sigma, delta=delta, grad_fn=grad_fn)
    if not pallas_supported(widths):
        raise ValueError(f"langevin_mlp: the Pallas kernel needs power-of-two widths >= 16, got {widths}")
    if precision == "bfloat16_out":  # the kernels' products stay on chip; what leaves it is bf16 anyway
        precision = "bfloat16"
    if implementation == "pallas_steps" and len(w.hidden_w) != 1:
        raise ValueError(f"langevin_mlp: implementation 'pallas_steps' needs a 2-layer critic, got widths {widths}")
    # The kernels' rows layout: one row per (state, sample, agent).
    R = B * N * n
    e_rows = jnp.broadcast_to(embed[:, None], (B, N, n, embed.shape[-1])).reshape(R, -1)
    c_rows = jnp.broadcast_to(weight[:, None], (B, N, n)).reshape(R)
    a_rows = jax.lax.stop_gradient(actions).reshape(R, d)
    # hp[3]: 0 for the fused kernel (see _kernel); pallas_steps puts each step's eta there.
    hp = jnp.stack([jnp.asarray(x, jnp.float32) for x in (eps, sigma, delta, 0.0)])
    if implementation == "pallas_steps":
        out = _pallas_steps(
            key, hp, e_rows, c_rows, a_rows, w, shape=actions.shape, cfg=cfg, precision=precision,
            block_rows=block_rows, block_cols=block_cols, block_k=block_k, chunk=chunk, num_warps=num_warps,
            num_stages=num_stages, interpret=interpret,
        )
    else:
        keys = jax.random.split(key, cfg.num_steps)
        noise = jax.vmap(lambda k: jax.random.normal(k, actions.shape, jnp.float32))(keys)  # [K, B, N, n, d]
        out = _pallas_langevin(
            hp, e_rows, c_rows, a_rows, noise.reshape(cfg.num_steps, R, d), w, cfg=cfg, precision=precision,
            block_rows=block_rows, num_warps=num_warps, num_stages=num_stages, interpret=interpret, chunk=chunk,
            stream=stream,
        )
    return jax.lax.stop_gradient(out.reshape(B, N, n, d))
