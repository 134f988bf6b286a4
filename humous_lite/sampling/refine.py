"""Runtime refinement (paper Sec. 3.4, Eq. 7-9): optimise the starting noise z so that the motion hits the hint.

    z (B, N, 263) --G: K-step DDIM of the spatial model (differentiable)--> x0 --denormalise, T--> joints
    loss(z) = reward(T(G(z)), c_s)  +  gamma * L_reg(z)                 Adam on z, per-sample unit gradients

:func:`ddim_chain` is G (eta = 0, classifier-free guidance, optional checkpointing per step);
:func:`reward` is Eq. 7, read as the mean Euclidean distance over the constrained entries ("l2", the
"average error" metric; motion DNO's "l1" and "mse" offered); :func:`probability_regularizer` is Eq. 8
with its sign corrected (it must penalise improbable noise; minimum 4 ln 2);
:func:`decorrelation_regularizer` is motion DNO's, for comparison; :func:`initial_noise` is the paper's
DDIM inversion with the text off (``init_text``: the null condition by default) or random noise;
:func:`refine` is the whole F(c_s, c_t). Where the paper is silent or off: its "lr from 1e-5" is a
fine-tuning rate that cannot move O(1) noise, so we follow motion DNO (warm-up, cosine decay, unit
per-sample gradients) at twice its lr; ``stop_below`` takes each sample out once its reward is met.
Figures and the optimiser's choice: docs/experiments.md, "The refinement's optimiser".
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import torch
from torch.utils.checkpoint import checkpoint
from tqdm.auto import tqdm

from ..checks import MAX_NOISE, as_int, check_hint_range, finite_number, float_tensor, guidance_scale
from ..data.hints import Hint, validate_hint
from ..diffusion import DDIMInverseScheduler, DDIMScheduler, ddim_invert, ddim_sample, guided
from ..losses import foot_contact_loss, planted_labels, safe_sqrt
from ..representation import features_to_joints
from ..schedules import warmup_cosine
from .setup import CFG_SCALE, prepare

LN2 = math.log(2.0)
INITS = ("inversion", "random")
INIT_TEXTS = ("null", "empty", "caption")
REWARDS = ("l2", "l1", "mse")
REGULARIZERS = ("probability", "decorrelation", "none")
FIRST_STEPS = ("skip", "model", "zero_eps")
MAX_BLOCK = 64
MAX_PERMUTATIONS = 10_000


@dataclass
class RefineConfig:
    # The fields keep their historical order: ``to_dict`` is written into the evaluation's results.json and
    # fingerprints its cached motions. The tag after each says its concern: [loop] the Adam iterations,
    # [chain] G(z), [loss] Eq. 9's terms, [init] the starting noise, [stop] leaving the loop early.
    steps: int = 400                 # [loop] Adam iterations (the paper's 400; stop_below makes most samples leave early)
    ddim_steps: int = 10             # [chain] K of G(z) (the paper's 10)
    lr: float = 0.1                  # [loop] twice motion DNO's 5e-2 (better at 40, 200 and 400 iterations)
    warmup: int = 50                 # [loop] linear warm-up iterations, then cosine decay to 0
    gamma: float = 0.01              # [loss] weight of the regulariser
    regularizer: str = "probability"  # [loss] "probability" (Tang et al.), "decorrelation" (motion DNO) or "none"
    init: str = "inversion"          # [init] "inversion" (the paper's: G's own sample, DDIM-inverted) or "random" (x_T)
    init_text: str = "null"          # [init] the inversion's text: "null" (the null condition: text off), "empty" ("") or "caption"
    init_cfg_scale: float | None = None  # [init] guidance scale of the inversion (None: cfg_scale; 1: no guidance)
    cfg_scale: float = CFG_SCALE     # [chain] classifier-free guidance scale inside G
    reward: str = "l2"               # [loss] "l2" (metres, per entry), "l1" (motion DNO) or "mse"
    normalize_grad: bool = True      # [loop] each sample's gradient to unit norm before Adam (motion DNO)
    checkpointing: bool = False      # [chain] recompute each DDIM step in the backward pass (less memory)
    num_permutations: int = 100      # [loss] S of Eq. 8
    block: int = 4                   # [loss] k of Eq. 8
    early_stop_tol: float = 0.0      # [stop] stop when the mean reward improved by less than this fraction ...
    early_stop_every: int = 20       # [stop] ... over the last this many iterations (0 tolerance: never stop)
    stop_below: float = 0.005        # [stop] per sample: freeze a sample once its reward is below this (m; 0: never)
    inversion_steps: int = 0         # [init] K of the DDIM inversion (0: the same K as G)
    skate_weight: float = 0.3        # [loss] weight of MDM's foot-contact term (0: the paper's loss, Eq. 9)
    inversion_first_step: str = "skip"   # [init] diffusion.ddim_invert: "skip" (from the chain's state at t_1), "model", "zero_eps"
    seed: int = 0                    # [init] x_T per caption (seeding), and the regularisers' draws (seed + 1)

    def to_dict(self):
        return asdict(self)


#: the paper's settings: 400 iterations through DDIM-10 for every sample, its loss only (no foot-contact term)
PAPER = RefineConfig(steps=400, warmup=50, skate_weight=0.0, stop_below=0.0)


# ---------------------------------------------------------------------------------------------- G(z)
def ddim_chain(denoise, z: torch.Tensor, scheduler: DDIMScheduler, checkpointing: bool = False) -> torch.Tensor:
    """G(z): deterministic DDIM from ``z`` (at the noisiest grid level) to normalised features, differentiable.

    ``denoise(x_t, t (B,)) -> x0_hat`` (already guided). With ``checkpointing`` each step's activations
    are recomputed in the backward pass instead of stored: memory of one step instead of K.
    """
    x = z
    for t in scheduler.timesteps.tolist():
        tt = torch.full((x.shape[0],), t, dtype=torch.long, device=x.device)

        def step(x_in, tt=tt, t=t):
            return scheduler.step(denoise(x_in, tt), t, x_in).prev_sample
        x = checkpoint(step, x, use_reentrant=False) if checkpointing and x.requires_grad else step(x)
    return x


# -------------------------------------------------------------------------------------------- reward
def reward(joints: torch.Tensor, hint: Hint, kind: str = "l2", check: bool = True) -> torch.Tensor:
    """Per-sample distance ``(B,)`` between joints ``(B, N, 22, 3)`` and the hint, over its constrained entries.

    "l2": mean Euclidean distance (m); "l1": mean absolute coordinate error (m, motion DNO);
    "mse": mean squared Euclidean distance (m^2). ``check``: refuse a sample with no constrained entry
    (a read-back from the device; :func:`refine` checks once, before its loop, and passes False).
    """
    m = hint.mask.to(joints.dtype)
    count = m.flatten(1).sum(1)
    if check and (count == 0).any():
        raise ValueError(f"hint.mask: samples {(count == 0).nonzero()[:, 0].tolist()} have no constrained entry; "
                         "refinement needs at least one target per sample")
    diff = (joints - hint.positions) * m[..., None]
    if kind == "l2":
        per = safe_sqrt((diff ** 2).sum(-1)) * m
    elif kind == "l1":
        per = diff.abs().sum(-1) / 3
    elif kind == "mse":
        per = (diff ** 2).sum(-1)
    else:
        raise ValueError(f"reward: expected 'l2', 'l1' or 'mse', got {kind!r}")
    return per.flatten(1).sum(1) / count


# ------------------------------------------------------------------------------------- regularisers
def _log_p(z: torch.Tensor, k: int) -> torch.Tensor:
    """log p1 + log p2 of Tang et al. for each row of ``z (S, D)`` with D divisible by k."""
    s, d = z.shape
    n = d // k
    blocks = z.reshape(s, n, k)
    m1 = blocks.mean(1).norm(dim=-1)                                   # ||row mean||_2
    cov = blocks.transpose(1, 2) @ blocks / n - torch.eye(k, dtype=z.dtype, device=z.device)
    m2 = torch.linalg.eigvalsh(cov).abs().max(-1).values              # spectral norm of a symmetric matrix
    log_p1 = torch.clamp(-n * m1 ** 2 / (2 * k), max=-LN2)
    delta = torch.clamp(torch.sqrt(1 + m2) - 1 - math.sqrt(k / n), min=0)
    log_p2 = torch.clamp(-n * delta ** 2 / 2, max=-LN2)
    return log_p1 + log_p2


def probability_regularizer(z: torch.Tensor, lengths=None, k: int = 4, num_permutations: int = 100,
                            generator: torch.Generator | None = None, size: int | None = None) -> torch.Tensor:
    """Eq. 8 (sign corrected), per sample: ``(B,)`` for ``z (B, N, 263)``; minimum 4 ln 2 = 2.77.

    Tang et al. 2024: flatten a sample's noise to D values, cut it into n = D / k rows of k consecutive
    values (Z, n x k); M1 = ||mean of the rows||_2, M2 = spectral norm of (Z^T Z / n - I_k). Under
    z ~ N(0, I) both are small, and the tail bounds give log p1 = min(-n M1^2 / (2k), -ln 2) and, with
    delta = max(sqrt(1 + M2) - 1 - sqrt(k / n), 0), log p2 = min(-n delta^2 / 2, -ln 2).
    L_reg = -[(log p1 + log p2)(z) + mean over S random permutations P of (log p1 + log p2)(P z)]: the
    permutations catch structure that consecutive blocks miss. The paper writes +E[log p1 + log p2] and
    minimises it, which would reward improbable noise; Tang et al.'s code negates it, as here.

    Only the real frames of each sample count (``lengths``; padding frames are not part of the motion).
    When D is not a multiple of k, the last D mod k values are left out (at most k - 1 of thousands).

    ``size``: the length of the shared permutations (below); None takes the batch's largest D. A fixed
    ``size`` (refine passes the model's longest clip) makes the draws, and so each sample's value, the
    same whatever else is in the batch.
    """
    b, n, c = z.shape
    lengths = [n] * b if lengths is None else [int(v) for v in lengths]
    sizes = [(length * c // k) * k for length in lengths]
    for i, d in enumerate(sizes):
        if d < k:
            raise ValueError(f"z: sample {i} has {lengths[i] * c} values, fewer than one block of k = {k}")
    # One set of S permutations of the largest D per call, shared by the samples: a sample with fewer
    # values takes, from each, the entries below its own D in the order they appear, which is again a
    # uniformly random permutation (the relative order of any subset of a uniform permutation is uniform).
    # Each sample's L_reg is the reference's estimator; only the samples' draws are no longer independent.
    # randperm is O(D) each, where sorting S x D random keys cost a fifth of an iteration.
    d_max = max(sizes) if size is None else int(size)
    if d_max < max(sizes):
        raise ValueError(f"size: expected at least the largest sample's {max(sizes)} values, got {d_max}")
    # Drawn and cut on the CPU (the generator's stream is the same on every device), then moved.
    shared = torch.stack([torch.randperm(d_max, generator=generator) for _ in range(num_permutations)])
    subsets = {d_max: shared.to(z.device)}
    out = []
    for i, (length, d) in enumerate(zip(lengths, sizes)):
        flat = z[i, :length].reshape(-1)[:d]
        if d not in subsets:
            subsets[d] = shared[shared < d].reshape(num_permutations, d).to(z.device)
        perms = subsets[d]
        rows = torch.cat([flat[None], _permute(flat, perms)], 0)  # identity first, then the permutations
        lp = _log_p(rows, k)
        out.append(-(lp[0] + lp[1:].mean()))
    return torch.stack(out)


class _Permute(torch.autograd.Function):
    """``flat[perms]`` for permutations ``perms (S, D)``, with a backward that gathers through the inverse
    permutations instead of scatter-adding (indexing's own backward, several times slower on a CPU)."""

    @staticmethod
    def forward(ctx, flat, perms):
        ctx.save_for_backward(perms)
        return flat[perms]

    @staticmethod
    def backward(ctx, grad):
        (perms,) = ctx.saved_tensors
        inverse = torch.empty_like(perms)
        inverse.scatter_(1, perms, torch.arange(perms.shape[1], device=perms.device).expand_as(perms))
        return grad.gather(1, inverse).sum(0), None


_permute = _Permute.apply


def permutation_size(model, k: int = 4) -> int:
    """The length of the regulariser's shared permutations in :func:`refine`: the noise of the model's
    longest clip, cut to a multiple of ``k``. Fixed per model, so that the draws do not depend on the batch."""
    cfg = model.model.config
    return (cfg.max_frames * cfg.feature_dim // k) * k


def _pow2(length: int) -> int:
    return 1 << max(int(math.ceil(math.log2(max(length, 2)))), 1)


def decorrelation_regularizer(z: torch.Tensor, lengths=None, generator: torch.Generator | None = None,
                              max_length: int | None = None) -> torch.Tensor:
    """Motion DNO's multi-scale lag-1 autocorrelation penalty along time, per sample ``(B,)``.

    Pad the real frames to the next power of two with fresh N(0, 1) values; at each scale add
    (mean of z * roll(z, 1, time))^2, then average-pool time by 2, until at most 2 frames are left.

    The padding values are one block drawn per call and shared by the samples (each takes the rows it
    needs), as long as the padding of a ``max_length``-frame clip (None: the batch's longest), so that
    with a fixed ``max_length`` the draws do not depend on the batch.
    """
    b, n, c = z.shape
    lengths = [n] * b if lengths is None else [int(v) for v in lengths]
    rows = _pow2(max(lengths) if max_length is None else int(max_length))
    pad = torch.randn(rows, c, generator=generator).to(z)
    out = []
    for i, length in enumerate(lengths):
        x = z[i, :length]
        size = _pow2(length)
        if size - length > rows:
            raise ValueError(f"max_length: expected at least the batch's longest clip ({max(lengths)} frames), got {max_length}")
        if size > length:
            x = torch.cat([x, pad[:size - length]], 0)
        total = z.new_zeros(())
        while x.shape[0] > 2:
            total = total + (x * torch.roll(x, 1, 0)).mean() ** 2
            x = 0.5 * (x[0::2] + x[1::2])
        out.append(total)
    return torch.stack(out)


# ------------------------------------------------------------------------------------ the whole F
def _check_model(model, need_spatial: bool):
    if need_spatial and not model.spatial:
        raise ValueError("model: this refinement needs a model with a spatial branch (zoo.load('spatial_cycle')); "
                         "for the text-only DNO baseline pass spatial=False")


def _check_config(config: RefineConfig):
    """Counts that must be positive integers and scales that must be finite (a NaN learning rate or
    ``steps=0`` would otherwise return the unrefined motion or a NaN one without a word)."""
    if not isinstance(config, RefineConfig):
        raise ValueError(f"config: expected a RefineConfig, got {type(config).__name__}")
    for name in ("steps", "ddim_steps"):
        as_int(getattr(config, name), f"config.{name}", minimum=1)
    for name, least in (("warmup", 0), ("inversion_steps", 0), ("early_stop_every", 1), ("num_permutations", 1),
                        ("block", 1), ("seed", 0)):
        as_int(getattr(config, name), f"config.{name}", minimum=least)
    for name in ("lr", "gamma", "cfg_scale", "early_stop_tol", "stop_below", "skate_weight"):
        finite_number(getattr(config, name), f"config.{name}")
    for name in ("lr", "gamma", "early_stop_tol", "stop_below", "skate_weight"):
        if getattr(config, name) < 0:  # a negative weight would reward what the term penalises
            raise ValueError(f"config.{name}: expected a number >= 0, got {getattr(config, name)!r}")
    if config.lr == 0:
        raise ValueError("config.lr: expected a number > 0 (0 returns the starting motion unrefined), got 0")
    if not 1 <= config.block <= MAX_BLOCK:  # Eq. 8's rows of k values; a huge k leaves too few rows to test
        raise ValueError(f"config.block: expected an integer in 1..{MAX_BLOCK} (Tang et al. use 4), got {config.block!r}")
    if config.num_permutations > MAX_PERMUTATIONS:
        raise ValueError(f"config.num_permutations: expected at most {MAX_PERMUTATIONS} (each costs a pass over z "
                         f"per iteration; the paper's S is 100), got {config.num_permutations!r}")
    if config.init not in INITS:
        raise ValueError(f"config.init: expected one of {INITS}, got {config.init!r}")
    if config.init_text not in INIT_TEXTS:
        raise ValueError(f"config.init_text: expected one of {INIT_TEXTS}, got {config.init_text!r}")
    guidance_scale(config.cfg_scale, "config.cfg_scale")
    if config.init_cfg_scale is not None:
        guidance_scale(config.init_cfg_scale, "config.init_cfg_scale")
    for name in ("reward", "regularizer", "inversion_first_step"):
        allowed = {"reward": REWARDS, "regularizer": REGULARIZERS, "inversion_first_step": FIRST_STEPS}[name]
        if getattr(config, name) not in allowed:
            raise ValueError(f"config.{name}: expected one of {allowed}, got {getattr(config, name)!r}")


def initial_noise(model, captions, lengths, hint: Hint, config: RefineConfig, spatial: bool = True,
                  progress: bool = False, x_T: torch.Tensor | None = None) -> torch.Tensor:
    """z_0 for the refinement (Sec. 3.4, "Initialization"), ``(B, N, 263)``.

    "inversion": sample x = G(c_s, c_t, x_T) with the model (K = ``inversion_steps``, default G's K),
    then DDIM-invert x with the text ``init_text``: "null" is the model's null condition (the text-off
    model of classifier-free training, so guidance does not apply), "empty" the caption "", "caption"
    the real one, each guided at ``init_cfg_scale`` (None: ``cfg_scale``; 1: none). "random": x_T itself
    (the noise the unrefined sample came from). ``x_T``: that noise; None draws it per sample from
    ``config.seed`` as :meth:`~humous_lite.sampling.pipeline.TextToMotion.sample` does.

    Where the inversion starts (``inversion_first_step``) is our choice, the paper does not say. The last
    DDIM step (t_1 -> clean) of an x0-predicting model discards the sample's noise, and inverting it
    divides the model's error by sqrt(1 - abar_0) ~ 0.006. The default "skip" inverts from the chain's
    own state at t_1, known because we just sampled it; "model" and "zero_eps" invert the clean motion as
    in :func:`~humous_lite.diffusion.ddim_invert`.
    """
    _check_config(config)
    k = config.inversion_steps or config.ddim_steps
    s = prepare(model, captions, lengths, hint, steps=k, cfg_scale=config.cfg_scale, seed=config.seed, x_T=x_T,
                spatial=spatial)
    if config.init == "random":
        return s.x_T
    with torch.no_grad():
        x0, states = ddim_sample(s.denoiser, s.x_T, s.scheduler, progress=False, return_states=True)
        start = states[-2] if config.inversion_first_step == "skip" else x0 * s.mask[..., None]
        text = s.text if config.init_text == "caption" else model.encoder().encode([""] * len(s.captions)).to(s.device)
        raw = s.raw_denoiser(text)
        if config.init_text == "null":
            def den(x, t):
                return raw(x, t, True)
        else:
            den = guided(raw, config.cfg_scale if config.init_cfg_scale is None else config.init_cfg_scale)
        inv = DDIMInverseScheduler(model.diffusion)
        inv.set_timesteps(k)
        return ddim_invert(den, start, inv, progress=progress, first_step=config.inversion_first_step)


def lr_warmup_times_cosine(step: int, config: RefineConfig) -> float:
    """motion DNO's schedule: linear warm-up over ``warmup`` iterations times a cosine decay over all of them."""
    return warmup_cosine(step, config.steps, config.warmup, config.lr, cosine_from="start")


@dataclass
class RefineResult:
    features: torch.Tensor        # (B, N, 263) normalised
    joints: torch.Tensor          # (B, N, 22, 3) metres
    z: torch.Tensor               # the optimised noise
    z_init: torch.Tensor
    history: list = field(default_factory=list)   # per iteration: reward, reg, z_norm (mean per sample), seconds


def refine_step(model, z: torch.Tensor, optimizer: torch.optim.Optimizer, it: int, denoise, scheduler: DDIMScheduler,
                target: Hint, lengths: torch.Tensor, mask: torch.Tensor, config: RefineConfig,
                generator: torch.Generator | None = None, rows: torch.Tensor | None = None):
    """One iteration of Eq. 9 on the noise ``z (B, N, D)``, a leaf that ``optimizer`` (Adam) holds.

    G(z) -> joints -> reward to ``target`` + gamma L_reg(z) (+ the foot term) -> each sample's gradient at unit
    norm -> Adam at the learning rate of iteration ``it``. ``rows`` (CPU indices): only these samples run
    the chain (``denoise``, ``target`` and ``lengths`` are theirs; ``mask (B, N)`` is the whole batch's).
    The model's weights should not require gradients. Returns the reward, L_reg and foot term ``(B_rows,)``."""
    z_a = z if rows is None else z[rows]
    frame_mask = mask[..., None].to(z.dtype)
    x0 = ddim_chain(denoise, z_a, scheduler, config.checkpointing) * (frame_mask if rows is None else frame_mask[rows])
    feats = model.normalizer.denormalize(x0)
    joints = features_to_joints(feats)
    r = reward(joints, target, config.reward, check=False)
    skate = foot_contact_loss(joints, planted_labels(feats), lengths) if config.skate_weight > 0 else torch.zeros_like(r)
    if config.regularizer == "probability" and config.gamma > 0:
        reg = probability_regularizer(z_a, lengths, config.block, config.num_permutations, generator,
                                      size=permutation_size(model, config.block))
    elif config.regularizer == "decorrelation" and config.gamma > 0:
        reg = decorrelation_regularizer(z_a, lengths, generator, max_length=model.model.config.max_frames)
    else:
        reg = torch.zeros_like(r)
    loss = (r + config.gamma * reg + config.skate_weight * skate).sum()  # a sum: each sample's gradient is its own
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    with torch.no_grad():
        grad = z.grad * frame_mask  # padding frames are not part of the motion
        if config.normalize_grad:
            grad = grad / grad.flatten(1).norm(dim=1).clamp_min(1e-12)[:, None, None]
        z.grad.copy_(grad)
    for group in optimizer.param_groups:
        group["lr"] = lr_warmup_times_cosine(it, config)
    optimizer.step()
    return r.detach(), reg.detach(), skate.detach()


def refine(model, captions, lengths, hint: Hint, config: RefineConfig = RefineConfig(), spatial: bool = True,
           z_init: torch.Tensor | None = None, progress: bool = True, target: Hint | None = None) -> RefineResult:
    """F(c_s, c_t): optimise the noise of ``model`` so that its motions meet ``hint`` (Eq. 9).

    The batch driver around :func:`refine_step`: a sample whose reward is under ``stop_below`` leaves the
    batch at the noise that reached it, the mean reward may stop the loop (``early_stop_tol``), and the
    history records every iteration. ``spatial=False`` refines through the text-only path (the DNO
    baseline of Table 1): a text-only model, or a spatial model with its branch unused. ``z_init``
    overrides :func:`initial_noise`. ``target``: what the reward measures, when it differs from what the
    spatial branch reads (default: the hint itself). Chaining (Eq. 10) needs it: its dense target covers
    all 22 joints, while the branch was trained on the six controllable ones and gets only those.
    """
    _check_model(model, spatial)
    _check_config(config)
    if hint is None:
        raise ValueError("hint: expected a Hint(positions, mask) with the targets to refine towards, got None")
    s = prepare(model, captions, lengths, hint, steps=config.ddim_steps, cfg_scale=config.cfg_scale, seed=config.seed,
                spatial=spatial)
    captions, lengths, hint, n = s.captions, s.lengths, s.hint, s.mask.shape[1]
    if target is None:
        target = hint
    else:
        target = validate_hint(target.to("cpu") if isinstance(target, Hint) else target, lengths, controllable=None)[:, :n]
        check_hint_range(target, "target.positions")
        target = target.to(s.device)
    empty = (target.mask.flatten(1).sum(1) == 0).cpu()
    if empty.any():
        raise ValueError(f"hint.mask: samples {empty.nonzero()[:, 0].tolist()} have no "
                         "constrained entry; refinement needs at least one target per sample")
    shape = s.shape
    if z_init is None:
        z_init = initial_noise(model, captions, lengths, hint, config, spatial, progress=False)
    z_init = float_tensor(z_init, "z_init", f"{shape} (the initial noise)", bound=MAX_NOISE)
    if z_init.shape != shape:
        raise ValueError(f"z_init: expected shape {shape}, got {tuple(z_init.shape)}")
    z_init = z_init.to(s.device)
    den, sched = s.denoiser, s.scheduler
    # The regularisers' draws: one stream for the batch, of a fixed size per iteration (that of the
    # model's longest clip), so that a sample's refinement does not depend on the rest of its batch.
    gen = torch.Generator().manual_seed(config.seed + 1)
    z = z_init.clone().requires_grad_(True)
    opt = torch.optim.Adam([z], lr=config.lr)
    history, last_check = [], None
    # Per-sample stopping (``stop_below``): a sample whose reward is under the threshold is frozen at the
    # noise that reached it and leaves the batch, so the chain runs on the samples still moving only.
    # ``active`` lives on the CPU: which rows run is decided on the host, from one (B,) read-back per iteration.
    active = torch.arange(len(captions))
    frozen = z_init.new_zeros(z_init.shape)
    last_r, last_reg, last_skate = (torch.full((len(captions),), float("nan"), device=s.device) for _ in range(3))
    sub = None  # (denoiser, target, lengths) of the active rows, rebuilt when the set shrinks
    params = [p for p in model.model.parameters()]
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)  # gradients for z only: no weight gradients are computed
    try:
        bar = tqdm(range(config.steps), desc="refining noise", disable=not progress)
        for it in bar:
            t0 = time.perf_counter()
            everyone = len(active) == len(captions)
            if sub is None:
                sub = (den, target, lengths) if everyone else (s.guided_denoiser(rows=active), target[active], lengths[active])
            before = z.detach().clone() if config.stop_below > 0 else None  # the noise whose reward is computed
            den_a, target_a, len_a = sub
            r, reg, skate = refine_step(model, z, opt, it, den_a, sched, target_a, len_a, s.mask, config, gen,
                                        rows=None if everyone else active)
            with torch.no_grad():
                last_r[active], last_reg[active], last_skate[active] = r, reg, skate
                done = active[(r < config.stop_below).cpu()] if config.stop_below > 0 else active[:0]
                if len(done):
                    frozen[done] = before[done]
                    active = active[~torch.isin(active, done)]
                    sub = None
                if len(active) < len(captions):  # Adam's momentum would still move the frozen rows
                    keep = torch.ones(len(captions), dtype=torch.bool)
                    keep[active] = False
                    rows = keep.nonzero()[:, 0]
                    z[rows] = frozen[rows]
                z_norm = torch.stack([z[i, :lengths[i]].std() for i in range(len(z))])
            history.append({"step": it, "reward": last_r.clone(), "reg": last_reg.clone(), "skate": last_skate.clone(),
                            "z_std": z_norm, "active": len(r), "seconds": time.perf_counter() - t0})
            if progress:
                bar.set_postfix(reward=f"{float(last_r.mean()):.4f}", active=len(r))
            if not len(active):
                break
            if config.early_stop_tol > 0 and (it + 1) % config.early_stop_every == 0:
                now = float(last_r.mean())  # all samples, the frozen ones at their last reward
                if last_check is not None and now > last_check * (1 - config.early_stop_tol):
                    break
                last_check = now
    finally:
        for p, f in zip(params, flags):
            p.requires_grad_(f)
    for h in history:  # read back once, after the loop
        h.update({k: h[k].tolist() for k in ("reward", "reg", "skate", "z_std")})
    with torch.no_grad():
        x0 = ddim_chain(den, z.detach(), sched) * s.mask[..., None].to(z.dtype)
        joints = features_to_joints(model.normalizer.denormalize(x0))
    return RefineResult(x0, joints, z.detach(), z_init, history)
