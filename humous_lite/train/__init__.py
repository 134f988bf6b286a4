"""Training the denoisers: the x0 loss (Eq. 3), and for the spatial branch the cycle loss (Eq. 4-6).

``TrainConfig.base`` empty trains a text-to-motion MDM from scratch. ``base`` naming a text-to-motion
checkpoint (a zoo name or a file) trains the spatial branch of :class:`~humous_lite.models.controlnet.SpatialMDM`
on that frozen MDM, with OmniControl's training hints (:func:`~humous_lite.data.hints.training_hints`)
and optionally the cycle loss (:func:`cycle_loss`).

Every random draw of the loop (batch indices, timesteps, noise, condition dropout, the dataset's crops and
captions, dropout masks) comes from generators saved in the checkpoint, so ``train(resume=ckpt)``
continues bit for bit (on CPU).
Batches: with ``length_buckets`` a batch is a random window of the clips sorted by length, cropped to its
longest clip (rounded up to a multiple of 4) rather than 196 frames; the synthetic clips average 5.5 s,
so this roughly halves a step's cost against random batches, whose longest clip is nearly always ~196.
"""
from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..weights import zoo
from ..weights.io import load_checkpoint
from ..weights.io import save_checkpoint
from ..data.hints import Hint, hint_statistics, protocol_hints, training_hints
from ..data.humanml3d import HumanML3D, collate
from ..data.spec import resolve_data
from ..diffusion import GaussianDiffusion
from ..losses import contact_labels, foot_contact_loss
from ..models.controlnet import SpatialMDM
from ..models.mdm import MDM, MDMConfig
from ..representation import (Normalizer, features_to_joints,
                             features_to_joints_np)
from ..representation_abs import (REPRESENTATIONS, abs_normalizer,
                                 joints_batch_to_abs, to_joints)
from ..schedules import warmup_cosine
from ..skeleton import FPS
from ..text import get_text_encoder
from . import ddp
from ..checks import as_device


@dataclass
class TrainConfig:
    data: str = "synthetic:2000:1"   # a HumanML3D folder, or "synthetic:<num motions>:<seed>" (built on demand)
    steps: int = 6000
    batch_size: int = 64
    lr: float = 2e-4
    warmup: int = 200
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    schedule: str = "cosine"
    text_encoder: str = "minilm"
    seed: int = 0
    log_every: int = 50
    length_buckets: bool = True      # batches of clips of similar length (see the module docstring)
    # spatial control (Sec. 3.2-3.3); unused when ``base`` is empty
    base: str = ""                   # the frozen text-to-motion MDM: a zoo name or a checkpoint file
    injection: str = "cross_attention"   # or "additive" (OmniControl's zero-linear injection)
    cycle_weight: float = 0.0        # lambda of Eq. 6 (0: no cycle loss)
    t_thre: int = 200                # Eq. 6: the cycle loss applies where t <= t_thre
    new_layer_lr_scale: float = 1.0  # learning-rate factor of the layers with no pretrained weights (see below)
    t_sampling: str = "uniform"      # training timesteps: "uniform" or "cubic" (more high noise; sample_timesteps)
    train_base: bool = False         # also train the MDM under the branch (OmniControl trains every parameter)
    hint_sampling: str = "omnicontrol"   # training hints: "omnicontrol" (training_hints) or "protocol" (protocol_hints, the evaluation's densities)
    # what the denoiser predicts: "humanml3d" (the 263 features) or "absolute" (22 x 3 global positions,
    # representation_abs); an absolute model is trained on the same clips, lifted with T per crop
    representation: str = "humanml3d"
    # MDM's geometric losses (Tevet et al. 2023, Sec. 3), on global joints through T: see geometric_losses
    pos_weight: float = 0.0          # lambda_pos: joint positions, m^2
    vel_weight: float = 0.0          # lambda_vel: joint velocities, (m/s)^2
    foot_weight: float = 0.0         # lambda_foot: foot speed where the ground truth is in contact, (m/s)^2
    # fine-tuning a text-to-motion MDM: start from the EMA weights of ``init`` (a zoo name or a checkpoint
    # file) and train only the parameters whose names start with ``train_only`` (empty: all)
    init: str = ""
    train_only: str = ""
    # Gaussian noise (per-channel std) on the frozen sentence embedding, the result rescaled to the clean
    # embedding's norm: the paraphrases the caption templates never wrote land near the ones they did
    text_noise: float = 0.0

    def to_dict(self):
        return asdict(self)


#: how the spatial branch's training hints are drawn (TrainConfig.hint_sampling)
HINT_SAMPLINGS = {"omnicontrol": training_hints, "protocol": protocol_hints}


class CheckpointMismatch(ValueError):
    """A checkpoint does not fit the model it is loaded into."""


def config_differences(a: dict, b: dict) -> list[str]:
    keys = sorted(set(a) | set(b))
    return [f"{k}: checkpoint {a.get(k, '<missing>')!r} != expected {b.get(k, '<missing>')!r}" for k in keys if a.get(k) != b.get(k)]


def load_resumable(path, expect_config: MDMConfig | None = None, sha256: str | None = None) -> dict:
    """A training checkpoint (:func:`~humous_lite.weights.io.load_checkpoint`: weights only, sha256 checked),
    refused with the list of differences when its model config is not ``expect_config``."""
    ckpt = load_checkpoint(path, sha256)
    if expect_config is not None:
        diff = config_differences(ckpt["model_config"], expect_config.to_dict())
        if diff:
            raise CheckpointMismatch(f"checkpoint {path} does not match the model config:\n  " + "\n  ".join(diff))
    return ckpt


def lr_cosine_after_warmup(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to 10 % of the peak (``schedules.warmup_cosine``, "warmup_end")."""
    return warmup_cosine(step, cfg.steps, cfg.warmup, cfg.lr, floor=0.1)



T_SAMPLINGS = ("uniform", "cubic")


def sample_timesteps(batch_size: int, num_timesteps: int, kind: str = "uniform",
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """Training timesteps ``(B,)`` in ``0 .. num_timesteps - 1``.

    ``"uniform"``: MDM's and OmniControl's rule. ``"cubic"``: T2I-Adapter's non-uniform sampling (Mou et
    al. 2023, Sec. 3.4), t = (1 - u^3) T with u uniform, so P(t >= T/2) = 0.79 instead of 0.5. The reason
    carries over: the layout (here, where the body goes) is fixed by the first, high-noise steps of
    sampling, and at low noise x_t already says where the body is, so a control branch learns little there.
    No shipped recipe uses it (docs/experiments.md, "Where the hint is lost along the sampling chain").
    """
    if kind == "uniform":
        return torch.randint(0, num_timesteps, (batch_size,), generator=generator)
    if kind == "cubic":
        u = torch.rand(batch_size, generator=generator)
        return ((1 - u ** 3) * num_timesteps).long().clamp(0, num_timesteps - 1)
    raise ValueError(f"t_sampling: expected one of {T_SAMPLINGS}, got {kind!r}")


def cycle_loss(x0_hat: torch.Tensor, hint: Hint, normalizer: Normalizer, t: torch.Tensor, t_thre: int = 200,
               lift=features_to_joints, gated: float | None = None) -> torch.Tensor:
    """L_cycle of Eq. 5 with the gate of Eq. 6, as one scalar for the batch.

    ``x0_hat (B, N, 263)`` is the single-step prediction D(c_s, c_t, x_t, t) (normalised). It is
    denormalised and lifted to global joints with T; per sample, the Euclidean distance to the hint
    (metres) is averaged over the constrained entries, so both sides of Eq. 4 are masked explicitly:
    ``m_s * T(x0_hat)`` against ``m_s * c_s``. Only samples with ``t <= t_thre`` count, and the sum is
    divided by their number (+1e-10, as ControlNet++ does), so a batch without such samples gives 0.

    The paper gives neither L, lambda nor t_thre. We take the (not squared) Euclidean distance, which
    has the same unit as the control metrics and keeps a useful gradient at centimetre errors where a
    squared error vanishes, and lambda = 1. ``TrainConfig`` defaults to ControlNet++'s t_thre = 200 of
    1000: below it the noisy input still carries most of the motion (sqrt(abar_200) = 0.95 for the
    cosine schedule), and ControlNet++ needs that because its reward model (a segmenter, a depth net)
    is unreliable on the blurry one-step images of high noise levels. Here the "reward model" is T,
    exact on any prediction, and at high noise the hint is the one thing that pins down where the
    motion goes, so the shipped ``spatial_cycle`` uses t_thre = 1000 (every level; docs/experiments.md
    compares the two).

    ``lift`` is T of the model's representation (``representation_abs.to_joints``); for the absolute
    twin it is a reshape, and the loss is a reweighted part of the x0 loss on the hinted channels.

    ``gated``: the number of samples with ``t <= t_thre`` in the whole batch, when this is one rank's shard
    of it (``train.ddp``); by default the count of this batch.
    """
    joints = lift(normalizer.denormalize(x0_hat))
    m = hint.mask.to(joints.dtype)
    dist = torch.linalg.norm((joints - hint.positions) * m[..., None], dim=-1)  # (B, N, 22), zero off the mask
    per_sample = (dist * m).flatten(1).sum(1) / m.flatten(1).sum(1).clamp_min(1.0)
    gate = (t <= t_thre).to(joints.dtype)
    return (per_sample * gate).sum() / ((gate.sum() if gated is None else gated) + 1e-10)


def geometric_losses(x0_hat: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor, normalizer: Normalizer) -> dict:
    """MDM's geometric losses L_pos, L_vel, L_foot (Tevet et al. 2023, Sec. 3), scalars for the batch.

    Both motions are denormalised and lifted to *global* joints with T; over the real frames (``mask
    (B, N)``): L_pos = mean squared joint distance (m^2), L_vel = mean squared error of joint velocities
    (frame differences x 20 fps, (m/s)^2), L_foot = mean squared speed of the foot joints 7, 10, 8, 11 at
    the frames where the *ground truth* is in contact (its channels 259..262).

    Why global joints: in the 263 features the root's motion is 4 of 263 channels, so the x0 loss of Eq. 3
    barely sees a root-velocity error that, integrated over a clip, puts the body metres away. MDM computes
    these losses on the joints its representation holds (for HumanML3D it leaves them off); we take T's
    global joints because walking at the captioned speed is exactly what the text-only model got wrong.
    """
    j_hat = features_to_joints(normalizer.denormalize(x0_hat))
    with torch.no_grad():
        feats = normalizer.denormalize(x0)
        j = features_to_joints(feats)
    m = mask.to(j.dtype)
    m2 = m[:, 1:] * m[:, :-1]
    pos = ((j_hat - j) ** 2).sum(-1).mean(-1)                                   # (B, N)
    v_hat, v = (j_hat[:, 1:] - j_hat[:, :-1]) * FPS, (j[:, 1:] - j[:, :-1]) * FPS
    vel = ((v_hat - v) ** 2).sum(-1).mean(-1)                                    # (B, N-1)
    contact = (contact_labels(feats) > 0.5).to(j.dtype)                          # (B, N, 4)
    foot = foot_contact_loss(j_hat, contact, m.sum(1), squared=True, horizontal=False, reduction="batch")
    return {"pos": (pos * m).sum() / m.sum().clamp_min(1), "vel": (vel * m2).sum() / m2.sum().clamp_min(1), "foot": foot}


def load_base(spec: str):
    """The frozen text-to-motion model named by ``TrainConfig.base`` (zoo name or file), as a TextToMotion."""
    return zoo.load_spec(spec)


def joints_of(dataset: HumanML3D) -> list[np.ndarray]:
    """Global joints of every (whole) clip of a dataset, from its stored features with T."""
    return [features_to_joints_np(e.features) for e in dataset.entries]


@dataclass
class TrainState:
    model: MDM | SpatialMDM
    ema: MDM | SpatialMDM
    optimizer: torch.optim.Optimizer
    step: int = 0
    history: list = field(default_factory=list)


def _text_table(dataset: HumanML3D, encoder) -> dict:
    captions = sorted({a.caption for e in dataset.entries for a in e.annotations})
    emb = encoder.encode(captions)
    return {c: e for c, e in zip(captions, emb)}


@dataclass
class Run:
    """What one training run holds between steps (built by :func:`_setup`)."""
    config: TrainConfig
    model_config: MDMConfig
    dataset: HumanML3D
    encoder: object
    diffusion: GaussianDiffusion
    state: TrainState
    params: list
    gen: torch.Generator          # every draw of the loop (CPU: the same draws on every device and rank)
    model_gen: torch.Generator    # the model's own draws (condition dropout)
    spatial: dict | None
    out_norm: Normalizer
    texts: dict | None
    by_length: list
    device: torch.device
    ranks: ddp.Ranks

    @property
    def absolute(self) -> bool:
        return self.config.representation == "absolute"

    @property
    def per_step_seeds(self) -> bool:
        """Off the one-process CPU run, the model's own draws (condition dropout, dropout masks) come from
        seeds of (seed, step, rank), so that a resumed run needs no device generator's state."""
        return self.device.type != "cpu" or self.ranks.world > 1


def _check_config(config: TrainConfig, ranks: ddp.Ranks):
    if config.hint_sampling not in HINT_SAMPLINGS:
        raise ValueError(f"hint_sampling: expected one of {tuple(HINT_SAMPLINGS)}, got {config.hint_sampling!r}")
    if config.t_sampling not in T_SAMPLINGS:
        raise ValueError(f"t_sampling: expected one of {T_SAMPLINGS}, got {config.t_sampling!r}")
    if not (isinstance(config.text_noise, (int, float)) and 0 <= config.text_noise < float("inf")):
        raise ValueError(f"text_noise: expected a finite number >= 0 (the noise's std per channel), got {config.text_noise!r}")
    if config.train_base and not config.base:
        raise ValueError("train_base: only for spatial training, where base names the MDM under the branch; base is empty")
    if config.representation not in REPRESENTATIONS:
        raise ValueError(f"representation: expected one of {tuple(REPRESENTATIONS)}, got {config.representation!r}")
    geometric = config.pos_weight or config.vel_weight or config.foot_weight
    if config.representation == "absolute" and geometric:
        raise ValueError("pos_weight/vel_weight/foot_weight: MDM's geometric losses are for representation='humanml3d' "
                         "(on absolute positions they are the x0 loss itself); set them to 0")
    ddp.check_world(config.batch_size, ranks.world, "world size (torchrun --nproc-per-node)")
    if geometric and ranks.world > 1:
        raise ValueError(f"pos_weight/vel_weight/foot_weight: MDM's geometric losses train in one process only "
                         f"(their normalisers are per batch), got a world size of {ranks.world}; set them to 0")


def _setup(config: TrainConfig, model_config: MDMConfig, data_cache, device: torch.device, ranks: ddp.Ranks) -> Run:
    """The data, text encoder, model (on ``device``), EMA copy and optimiser of a run, before its first step."""
    root = resolve_data(config.data, data_cache)
    dataset = HumanML3D(root, "train", seed=config.seed)
    torch.manual_seed(config.seed)  # a trainable text encoder's initialisation
    encoder = get_text_encoder(config.text_encoder) if config.text_encoder != "bow" else \
        get_text_encoder("bow", captions=[a.caption for e in dataset.entries for a in e.annotations])
    if encoder.dim != model_config.text_dim:
        model_config = MDMConfig(**{**model_config.to_dict(), "text_dim": encoder.dim})
    if model_config.feature_dim != REPRESENTATIONS[config.representation]:
        model_config = MDMConfig(**{**model_config.to_dict(), "feature_dim": REPRESENTATIONS[config.representation]})
    diffusion = GaussianDiffusion(config.schedule)

    torch.manual_seed(config.seed)  # the denoiser's initialisation and dropout
    spatial = _spatial_extras(config, dataset, encoder) if config.base else None
    if spatial is not None:
        model_config = spatial["base"].model.config
        model = SpatialMDM(spatial["base"].model, spatial["hint_mean"], spatial["hint_std"], config.injection,
                           train_base=config.train_base)
        out_norm = spatial["base"].normalizer
    else:
        model = MDM(model_config)
        out_norm = _load_init(model, config, encoder, dataset) if config.init else \
            abs_normalizer(joints_of(dataset)) if config.representation == "absolute" else dataset.normalizer
    model.to(device)
    if encoder.trainable:
        encoder.to(device)
    params, groups = _parameters(model, config, encoder, spatial is not None)
    optimizer = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(config.seed)
    ema = copy.deepcopy(model).eval()
    for p in ema.parameters():
        p.requires_grad_(False)
    run = Run(config, model_config, dataset, encoder, diffusion, TrainState(model, ema, optimizer), params, gen, gen,
              spatial, out_norm, None, [], device, ranks)
    if run.per_step_seeds:
        run.model_gen = torch.Generator(device) if device.type != "meta" else torch.Generator()
    return run


def _parameters(model, config: TrainConfig, encoder, spatial: bool) -> tuple[list, list]:
    """The trained parameters, and the optimiser's groups (with their learning-rate factors)."""
    if spatial:
        params = model.trainable_parameters()
    elif config.train_only:
        for name, p in model.named_parameters():
            p.requires_grad_(name.startswith(config.train_only))
        params = [p for p in model.parameters() if p.requires_grad]
        if not params:
            raise ValueError(f"train_only: no parameter of the model starts with {config.train_only!r}")
    else:
        params = list(model.parameters()) + (list(encoder.parameters()) if encoder.trainable else [])
    if spatial and config.new_layer_lr_scale != 1.0:
        # The zero-initialised injections and the hint projection start from nothing, while the branch's
        # copied layers start from the pretrained MDM: a rate that moves the new layers quickly wrecks the
        # copies, a rate safe for the copies leaves the new layers near zero for thousands of steps.
        new = model.new_parameters()
        ids = {id(p) for p in new}
        return params, [{"params": [p for p in params if id(p) not in ids], "lr_scale": 1.0},
                        {"params": new, "lr_scale": config.new_layer_lr_scale}]
    return params, [{"params": params, "lr_scale": 1.0}]


def _resume(run: Run, resume):
    """The run's weights, optimiser, generators, step and history from checkpoint ``resume``."""
    config, state = run.config, run.state
    ckpt = load_resumable(resume, run.model_config)
    theirs = {**TrainConfig().to_dict(), **ckpt["train_config"]}  # fields added since: their defaults
    if theirs != config.to_dict():
        raise CheckpointMismatch("resume: the training recipe differs:\n  " + "\n  ".join(
            config_differences(theirs, config.to_dict())))
    state.model.load_state_dict(ckpt["model"])
    state.ema.load_state_dict(ckpt["ema"])
    state.optimizer.load_state_dict(ckpt["optimizer"])
    if run.encoder.trainable:
        run.encoder.load_state_dict(ckpt["text_encoder_state"])
    run.gen.set_state(ckpt["generator"])
    torch.set_rng_state(ckpt["torch_rng"])
    state.step, state.history = ckpt["step"], list(ckpt["history"])


def _draw_batch(run: Run, step: int) -> dict:
    """The global batch of ``step``, built on the host with every draw from ``run.gen``, and this rank's
    shard of it on the run's device."""
    config, dataset, gen, n = run.config, run.dataset, run.gen, len(run.dataset)
    dataset.set_epoch(step)  # each step's crops and captions are a pure function of (seed, step)
    if config.length_buckets:
        # a random window of the clips sorted by length: little padding in a batch
        start = int(torch.randint(0, max(n - config.batch_size, 0) + 1, (1,), generator=gen))
        idx = run.by_length[start:start + config.batch_size]
        idx = (idx * (config.batch_size // len(idx) + 1))[: config.batch_size]
    else:
        idx = torch.randint(0, n, (config.batch_size,), generator=gen).tolist()
    batch = collate([dataset[i] for i in idx])
    frames = int(math.ceil(int(batch["length"].max()) / 4) * 4)
    x0, mask = batch["motion"][:, :frames], batch["mask"][:, :frames]
    gt = None
    if run.absolute or run.spatial is not None:  # the clip's joints: the hints, and an absolute model's target
        with torch.no_grad():
            gt = features_to_joints(dataset.normalizer.denormalize(x0))
    if run.absolute:
        x0 = joints_batch_to_abs(gt, mask, run.out_norm)
    text = run.encoder.encode(batch["caption"]) if run.encoder.trainable else \
        torch.stack([run.texts[c] for c in batch["caption"]])
    if config.text_noise:  # drawn only when on, so that every other recipe keeps its random stream
        noisy = text + config.text_noise * torch.randn(text.shape, generator=gen).to(text.device)
        text = noisy * (text.norm(dim=-1, keepdim=True) / noisy.norm(dim=-1, keepdim=True))
    t = sample_timesteps(config.batch_size, run.diffusion.num_train_timesteps, config.t_sampling, gen)
    noise = torch.randn(x0.shape, generator=gen)
    hint = HINT_SAMPLINGS[config.hint_sampling](gt, batch["length"], generator=gen) if run.spatial is not None else None
    part, dev = run.ranks.shard(config.batch_size), run.device
    x0_here = x0[part].to(dev)
    out = {"x0": x0_here, "mask": mask[part].to(dev), "text": text[part].to(dev), "t": t[part].to(dev),
           "xt": run.diffusion.q_sample(x0_here, t[part], noise[part].to(dev)),  # t indexes the schedule's host table
           "hint": hint[part].to(dev) if hint is not None else None}
    if run.ranks.world > 1:  # the global normalisers of the losses (see ddp)
        out["frames"], out["frames_here"] = float(mask.sum()), float(mask[part].sum())
        out["gated"] = float((t <= config.t_thre).sum())
    return out


def _text_loss(run: Run, b: dict) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """A text-to-motion model's step loss: Eq. 3, plus MDM's geometric losses where weighted."""
    config = run.config
    pred = run.state.model(b["xt"], b["t"], b["text"], b["mask"], generator=run.model_gen)
    loss = diff_loss = _sharded(run, b, GaussianDiffusion.x0_loss(pred, b["x0"], b["mask"]))
    logged = {}
    if config.pos_weight or config.vel_weight or config.foot_weight:
        geo = geometric_losses(pred, b["x0"], b["mask"], run.dataset.normalizer)
        loss = loss + config.pos_weight * geo["pos"] + config.vel_weight * geo["vel"] + config.foot_weight * geo["foot"]
        logged = {f"{k}_loss": geo[k].detach() for k in ("pos", "vel", "foot")}
    return loss, diff_loss, logged


def _spatial_loss(run: Run, b: dict) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """The spatial branch's step loss: Eq. 3, plus the cycle loss of Eq. 4-6 where weighted."""
    config = run.config
    pred = run.state.model(b["xt"], b["t"], b["text"], b["mask"], hint=b["hint"], generator=run.model_gen)
    loss = diff_loss = _sharded(run, b, GaussianDiffusion.x0_loss(pred, b["x0"], b["mask"]))
    if config.cycle_weight <= 0:
        return loss, diff_loss, {}
    world = run.ranks.world
    cyc = cycle_loss(pred, b["hint"], run.out_norm, b["t"], config.t_thre, to_joints(config.representation),
                     gated=b["gated"] if world > 1 else None)
    if world > 1:
        cyc = cyc * world
    return diff_loss + config.cycle_weight * cyc, diff_loss, {"cycle_loss": cyc.detach()}


def _sharded(run: Run, b: dict, shard_loss: torch.Tensor) -> torch.Tensor:
    """A shard's frame-averaged loss as its share of the global batch's, times the world size (the ranks'
    mean gradient is then the one-process gradient; see ddp)."""
    if run.ranks.world == 1:
        return shard_loss
    return shard_loss * (run.ranks.world * b["frames_here"] / b["frames"])


def _update(run: Run, loss: torch.Tensor, step: int) -> torch.Tensor:
    """One AdamW step on ``loss`` (gradients averaged over the ranks, clipped) and the EMA update; the
    gradient norm (a tensor: read only when logged)."""
    config, state = run.config, run.state
    for g in state.optimizer.param_groups:
        g["lr"] = lr_cosine_after_warmup(step, config) * g.get("lr_scale", 1.0)
    state.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    ddp.average_gradients(run.params, run.ranks)
    grad_norm = torch.nn.utils.clip_grad_norm_(run.params, config.grad_clip)
    state.optimizer.step()
    with torch.no_grad():
        for pe, pm in zip(state.ema.parameters(), state.model.parameters()):
            pe.lerp_(pm, 1 - config.ema_decay)
    return grad_norm


def train_step(run: Run) -> dict:
    """One optimisation step of ``run``: its batch, loss and update. Tensors only (no host sync)."""
    step = run.state.step
    if run.per_step_seeds:
        seed = int(np.random.SeedSequence([run.config.seed, step, run.ranks.rank]).generate_state(1)[0])
        run.model_gen.manual_seed(seed)
        torch.manual_seed(seed)
    b = _draw_batch(run, step)
    loss, diff_loss, logged = (_text_loss if run.spatial is None else _spatial_loss)(run, b)
    grad_norm = _update(run, loss, step)
    run.state.step += 1
    return {"loss": diff_loss.detach(), "grad_norm": grad_norm, **logged}


def _log_entry(run: Run, running: list[dict], seconds: float, seen: int, step: int) -> dict:
    """The history line of the steps in ``running``: their losses read from the device in one transfer (and,
    with several ranks, summed over them in one all-reduce), averaged as the one-process loop averages."""
    keys = list(running[0])
    values = ddp.sum_over_ranks(torch.stack([torch.stack([r[k].float() for k in keys]) for r in running]), run.ranks)
    if run.ranks.world > 1:
        values = values / run.ranks.world
    columns = dict(zip(keys, zip(*values.tolist())))
    entry = {"step": run.state.step, "loss": float(np.mean(columns["loss"])), "lr": lr_cosine_after_warmup(step, run.config),
             "grad_norm": float(running[-1]["grad_norm"]), "samples_per_s": seen / seconds}
    if "cycle_loss" in columns:
        entry["cycle_loss"] = float(np.mean(columns["cycle_loss"]))
    if "pos_loss" in columns:
        per_step = list(zip(*(columns[k] for k in ("pos_loss", "vel_loss", "foot_loss"))))  # (steps, 3)
        entry.update(zip(("pos_loss", "vel_loss", "foot_loss"), np.mean(per_step, 0).tolist()))
    return entry


def train(config: TrainConfig = TrainConfig(), model_config: MDMConfig = MDMConfig(), out: str | os.PathLike | None = None,
          resume: str | os.PathLike | None = None, progress: bool = True, data_cache: Path | None = None,
          save_every: int = 1000, stop_after: int | None = None, device="cpu") -> dict:
    """Train (or resume) a text-to-motion MDM. Returns the final checkpoint payload (also written to ``out``).

    ``stop_after`` ends the run early after that many total steps (the schedule still follows
    ``config.steps``), which is how a run is interrupted and resumed in the tests. ``device``: where the
    model trains (``checks.as_device``). Inside an initialised ``torch.distributed`` process
    group (``torchrun -m humous_lite.train``), each rank trains on its shard of every batch and rank 0
    alone writes ``out`` (see ``train.ddp``).
    """
    dev, ranks = as_device(device, "device"), ddp.current()
    if dev.type == "meta":
        raise ValueError("device: expected a device with data, got 'meta' (shapes only: the losses cannot be logged; "
                         "train_step runs one step there)")
    _check_config(config, ranks)
    run = _setup(config, model_config, data_cache, dev, ranks)
    if resume is not None:
        _resume(run, resume)
    state = run.state
    run.texts = _text_table(run.dataset, run.encoder) if not run.encoder.trainable else None
    last = min(config.steps, stop_after or config.steps)
    run.by_length = sorted(range(len(run.dataset)), key=lambda i: (len(run.dataset.entries[i].features), i))
    _train_mode(state.model, config)
    desc = "training MDM" if run.spatial is None else f"training spatial branch ({config.injection}, cycle {config.cycle_weight:g})"
    bar = tqdm(total=last, initial=state.step, desc=desc, disable=not progress or not ranks.main)
    t0, seen, running = time.perf_counter(), 0, []
    while state.step < last:
        step = state.step
        running.append(train_step(run))
        seen += config.batch_size
        if state.step % config.log_every == 0 or state.step == last:
            state.history.append(_log_entry(run, running, time.perf_counter() - t0, seen, step))
            running = []
            bar.set_postfix(loss=f"{state.history[-1]['loss']:.4f}")
        bar.update(1)
        if out is not None and ranks.main and (state.step % save_every == 0 or state.step == last):
            save_checkpoint(out, _payload(run))
    bar.close()
    payload = _payload(run)
    if out is not None and ranks.main:
        save_checkpoint(out, payload)
    ddp.wait_for_everyone(ranks)   # the checkpoint is on disk when train returns, on every rank
    return payload


def _check_representation(what: str, spec: str, base, config: TrainConfig):
    if base.representation != config.representation:
        raise CheckpointMismatch(f"{what}: {spec!r} predicts the {base.representation!r} representation, "
                                 f"but representation={config.representation!r}")


def _load_init(model: MDM, config: TrainConfig, encoder, dataset: HumanML3D) -> Normalizer:
    """``config.init``'s EMA weights into ``model``. The two model configs may differ only in layers that
    the initial model lacks (``output_filter``), which keep their initialisation. Returns the initial
    model's normaliser, which the model keeps (for HumanML3D features, the data are normalised with it)."""
    base = load_base(config.init)
    _check_representation("init", config.init, base, config)
    if base.text_encoder != encoder.identity:
        raise CheckpointMismatch(f"init: {config.init!r} was trained with text encoder {base.text_encoder!r}, "
                                 f"but text_encoder={config.text_encoder!r} gives {encoder.identity!r}")
    if base.spatial:
        raise CheckpointMismatch(f"init: {config.init!r} is a spatial model; expected a text-to-motion MDM")
    theirs, mine = base.model.config.to_dict(), model.config.to_dict()
    if theirs["output_filter"] == 0:  # a filter may be added; any other difference is a mismatch
        theirs["output_filter"] = mine["output_filter"]
    diff = config_differences(theirs, mine)
    if diff:
        raise CheckpointMismatch(f"init: {config.init!r} does not fit the model config (only output_filter may be added):\n  "
                                 + "\n  ".join(diff))
    missing, unexpected = model.load_state_dict(base.model.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("output_filter.") for k in missing), (missing, unexpected)
    if encoder.trainable:  # a learned text encoder starts where the initial model's ended
        encoder.load_state_dict(base.text_state)
    if config.representation == "humanml3d":
        dataset.normalizer = base.normalizer
    return base.normalizer


def _train_mode(model, config: TrainConfig):
    """Training mode; when only some parameters train, the frozen layers run without dropout (as at
    inference), while the MDM's condition dropout (decided at the top module) stays on."""
    model.train()
    if config.train_only and not config.base:
        for child in model.children():
            child.eval()


def _spatial_extras(config: TrainConfig, dataset: HumanML3D, encoder) -> dict:
    """The frozen base model and the hint statistics of the training set, for spatial training."""
    base = load_base(config.base)
    if base.text_encoder != encoder.identity:
        raise CheckpointMismatch(f"base: {config.base!r} was trained with text encoder {base.text_encoder!r}, "
                                 f"but text_encoder={config.text_encoder!r} gives {encoder.identity!r}")
    _check_representation("base", config.base, base, config)
    if config.representation == "humanml3d":  # the base model's feature statistics, whatever data the branch is trained on
        dataset.normalizer = base.normalizer
    mean, std = hint_statistics(joints_of(dataset))
    return {"base": base, "hint_mean": mean, "hint_std": std}


def _payload(run: Run) -> dict:
    state, config, model_config, dataset, encoder, gen, spatial, out_norm = (
        run.state, run.config, run.model_config, run.dataset, run.encoder, run.gen, run.spatial, run.out_norm)
    extra = {} if spatial is None else {
        "kind": "spatial", "injection": config.injection, "hint_mean": spatial["hint_mean"], "hint_std": spatial["hint_std"],
        "base_step": spatial["base"].meta["step"]}
    return {**extra,
        "model": state.model.state_dict(), "ema": state.ema.state_dict(), "optimizer": state.optimizer.state_dict(),
        "model_config": model_config.to_dict(), "train_config": config.to_dict(),
        "mean": out_norm.mean, "std": out_norm.std,
        "text_encoder": encoder.identity, "text_encoder_state": encoder.state_dict() if encoder.trainable else None,
        "text_vocab": getattr(encoder, "vocab", None),
        "diffusion": {"schedule": config.schedule, "num_train_timesteps": 1000},
        "data": str(dataset.root.name), "step": state.step, "history": state.history,
        "generator": gen.get_state(), "torch_rng": torch.get_rng_state(),
    }
