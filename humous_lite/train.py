"""Training the denoisers: the x0 loss (Eq. 3), and for the spatial branch the cycle loss (Eq. 4-6).

``TrainConfig.base`` empty trains a text-to-motion MDM from scratch. ``base`` naming a text-to-motion
checkpoint (a zoo name or a file) trains the spatial branch of :class:`~humous_lite.models.controlnet.SpatialMDM`
on top of that frozen MDM, with OmniControl's training hints (one random controllable joint, a random
number of keyframes, see :func:`~humous_lite.data.hints.training_hints`) and optionally the cycle loss
(:func:`cycle_loss`).

Every random draw of the loop (batch indices, timesteps, noise, condition dropout, the dataset's crops
and captions, dropout masks) comes from generators whose state is saved in the checkpoint, so
``train(resume=ckpt)`` continues bit for bit where the run stopped (on CPU).

Batch layout: with ``length_buckets`` a batch is a random window of the training clips sorted by length,
and it is cropped to its longest clip (rounded up to a multiple of 4) instead of the full 196 frames. The
synthetic clips average 5.5 s, so this roughly halves the cost of a step compared with random batches,
whose longest clip is almost always near 196 frames.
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

from .weights import zoo
from .weights.io import load_checkpoint
from .weights.io import save_checkpoint
from .data.hints import Hint, hint_statistics, protocol_hints, training_hints
from .data.humanml3d import HumanML3D, collate
from .data.spec import resolve_data
from .diffusion import GaussianDiffusion
from .losses import contact_labels, foot_contact_loss
from .models.controlnet import SpatialMDM
from .models.mdm import MDM, MDMConfig
from .representation import (Normalizer, features_to_joints,
                             features_to_joints_np)
from .representation_abs import (REPRESENTATIONS, abs_normalizer,
                                 joints_batch_to_abs, to_joints)
from .schedules import warmup_cosine
from .skeleton import FPS
from .text import get_text_encoder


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


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to 10 % of the peak (``schedules.warmup_cosine``)."""
    return warmup_cosine(step, cfg.steps, cfg.warmup, cfg.lr, floor=0.1)


T_SAMPLINGS = ("uniform", "cubic")


def sample_timesteps(batch_size: int, num_timesteps: int, kind: str = "uniform",
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """Training timesteps ``(B,)`` in ``0 .. num_timesteps - 1``.

    ``"uniform"``: MDM's and OmniControl's rule. ``"cubic"``: T2I-Adapter's non-uniform sampling (Mou et
    al. 2023, Sec. 3.4), t = (1 - u^3) T with u uniform, so P(t >= T/2) = 0.79 instead of 0.5. The reason
    carries over: the layout (here, where the body goes) is fixed by the first, high-noise steps of
    sampling, and at low noise x_t already says where the body is, so a control branch learns little there.

    Measured (800 more steps on the shipped ``spatial_cycle``, lambda = 10, 32 test motions): the one-step
    estimate at t = 999 with the pelvis given at every frame lands 0.200 m from it (uniform: 0.343 m; the
    shipped branch 0.375 m, the text-only model 0.537 m), but sampled motions follow hints no better (DDIM-10,
    five joint/density settings: 0.409 m against 0.401 m), because the later steps lose what the first one
    got (see ``models/controlnet.py``). No shipped recipe uses it.
    """
    if kind == "uniform":
        return torch.randint(0, num_timesteps, (batch_size,), generator=generator)
    if kind == "cubic":
        u = torch.rand(batch_size, generator=generator)
        return ((1 - u ** 3) * num_timesteps).long().clamp(0, num_timesteps - 1)
    raise ValueError(f"t_sampling: expected one of {T_SAMPLINGS}, got {kind!r}")


def cycle_loss(x0_hat: torch.Tensor, hint: Hint, normalizer: Normalizer, t: torch.Tensor, t_thre: int = 200,
               lift=features_to_joints) -> torch.Tensor:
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
    """
    joints = lift(normalizer.denormalize(x0_hat))
    m = hint.mask.to(joints.dtype)
    dist = torch.linalg.norm((joints - hint.positions) * m[..., None], dim=-1)  # (B, N, 22), zero off the mask
    per_sample = (dist * m).flatten(1).sum(1) / m.flatten(1).sum(1).clamp_min(1.0)
    gate = (t <= t_thre).to(joints.dtype)
    return (per_sample * gate).sum() / (gate.sum() + 1e-10)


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


def train(config: TrainConfig = TrainConfig(), model_config: MDMConfig = MDMConfig(), out: str | os.PathLike | None = None,
          resume: str | os.PathLike | None = None, progress: bool = True, data_cache: Path | None = None,
          save_every: int = 1000, stop_after: int | None = None) -> dict:
    """Train (or resume) a text-to-motion MDM. Returns the final checkpoint payload (also written to ``out``).

    ``stop_after`` ends the run early after that many total steps (the schedule still follows
    ``config.steps``), which is how a run is interrupted and resumed in the tests.
    """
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
    absolute = config.representation == "absolute"
    if absolute and (config.pos_weight or config.vel_weight or config.foot_weight):
        raise ValueError("pos_weight/vel_weight/foot_weight: MDM's geometric losses are for representation='humanml3d' "
                         "(on absolute positions they are the x0 loss itself); set them to 0")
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
        params = model.trainable_parameters()
        out_norm = spatial["base"].normalizer
    else:
        model = MDM(model_config)
        out_norm = _load_init(model, config, encoder, dataset) if config.init else \
            abs_normalizer(joints_of(dataset)) if absolute else dataset.normalizer
        if config.train_only:
            for name, p in model.named_parameters():
                p.requires_grad_(name.startswith(config.train_only))
            params = [p for p in model.parameters() if p.requires_grad]
            if not params:
                raise ValueError(f"train_only: no parameter of the model starts with {config.train_only!r}")
        else:
            params = list(model.parameters()) + (list(encoder.parameters()) if encoder.trainable else [])
    if spatial is not None and config.new_layer_lr_scale != 1.0:
        # The zero-initialised injections and the hint projection start from nothing, while the branch's
        # copied layers start from the pretrained MDM: a rate that moves the new layers quickly wrecks the
        # copies, a rate safe for the copies leaves the new layers near zero for thousands of steps.
        new = model.new_parameters()
        ids = {id(p) for p in new}
        groups = [{"params": [p for p in params if id(p) not in ids], "lr_scale": 1.0},
                  {"params": new, "lr_scale": config.new_layer_lr_scale}]
    else:
        groups = [{"params": params, "lr_scale": 1.0}]
    optimizer = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(config.seed)
    ema = copy.deepcopy(model).eval()
    for p in ema.parameters():
        p.requires_grad_(False)
    state = TrainState(model, ema, optimizer)
    if resume is not None:
        ckpt = load_resumable(resume, model_config)
        theirs = {**TrainConfig().to_dict(), **ckpt["train_config"]}  # fields added since: their defaults
        if theirs != config.to_dict():
            raise CheckpointMismatch("resume: the training recipe differs:\n  " + "\n  ".join(
                config_differences(theirs, config.to_dict())))
        model.load_state_dict(ckpt["model"])
        ema.load_state_dict(ckpt["ema"])
        optimizer.load_state_dict(ckpt["optimizer"])
        if encoder.trainable:
            encoder.load_state_dict(ckpt["text_encoder_state"])
        gen.set_state(ckpt["generator"])
        torch.set_rng_state(ckpt["torch_rng"])
        state.step, state.history = ckpt["step"], list(ckpt["history"])
    texts = _text_table(dataset, encoder) if not encoder.trainable else None

    last = min(config.steps, stop_after or config.steps)
    n = len(dataset)
    by_length = sorted(range(n), key=lambda i: (len(dataset.entries[i].features), i))
    _train_mode(model, config)
    desc = "training MDM" if spatial is None else f"training spatial branch ({config.injection}, cycle {config.cycle_weight:g})"
    bar = tqdm(total=last, initial=state.step, desc=desc, disable=not progress)
    t0, seen, running, running_cycle, running_geo = time.perf_counter(), 0, [], [], []
    while state.step < last:
        step = state.step
        dataset.set_epoch(step)  # each step's crops and captions are a pure function of (seed, step)
        if config.length_buckets:
            # a random window of the clips sorted by length: little padding in a batch
            start = int(torch.randint(0, max(n - config.batch_size, 0) + 1, (1,), generator=gen))
            idx = by_length[start:start + config.batch_size]
            idx = (idx * (config.batch_size // len(idx) + 1))[: config.batch_size]
        else:
            idx = torch.randint(0, n, (config.batch_size,), generator=gen).tolist()
        batch = collate([dataset[i] for i in idx])
        frames = int(math.ceil(int(batch["length"].max()) / 4) * 4)
        x0, mask = batch["motion"][:, :frames], batch["mask"][:, :frames]
        if absolute or spatial is not None:  # the clip's joints: the hints, and an absolute model's target
            with torch.no_grad():
                gt = features_to_joints(dataset.normalizer.denormalize(x0))
        if absolute:
            x0 = joints_batch_to_abs(gt, mask, out_norm)
        text = encoder.encode(batch["caption"]) if encoder.trainable else torch.stack([texts[c] for c in batch["caption"]])
        if config.text_noise:  # drawn only when on, so that every other recipe keeps its random stream
            noisy = text + config.text_noise * torch.randn(text.shape, generator=gen)
            text = noisy * (text.norm(dim=-1, keepdim=True) / noisy.norm(dim=-1, keepdim=True))
        t = sample_timesteps(config.batch_size, diffusion.num_train_timesteps, config.t_sampling, gen)
        noise = torch.randn(x0.shape, generator=gen)
        xt = diffusion.q_sample(x0, t, noise)
        if spatial is None:
            pred = model(xt, t, text, mask, generator=gen)
            loss = diff_loss = GaussianDiffusion.x0_loss(pred, x0, mask)
            if config.pos_weight or config.vel_weight or config.foot_weight:
                geo = geometric_losses(pred, x0, mask, dataset.normalizer)
                loss = loss + config.pos_weight * geo["pos"] + config.vel_weight * geo["vel"] + config.foot_weight * geo["foot"]
                running_geo.append([geo[k].item() for k in ("pos", "vel", "foot")])
        else:
            hint = HINT_SAMPLINGS[config.hint_sampling](gt, batch["length"], generator=gen)
            pred = model(xt, t, text, mask, hint=hint, generator=gen)
            loss = diff_loss = GaussianDiffusion.x0_loss(pred, x0, mask)
            if config.cycle_weight > 0:
                cyc = cycle_loss(pred, hint, out_norm, t, config.t_thre, to_joints(config.representation))
                loss = diff_loss + config.cycle_weight * cyc
                running_cycle.append(cyc.item())
        for g in optimizer.param_groups:
            g["lr"] = lr_at(step, config) * g.get("lr_scale", 1.0)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
        optimizer.step()
        with torch.no_grad():
            for pe, pm in zip(ema.parameters(), model.parameters()):
                pe.lerp_(pm, 1 - config.ema_decay)
        state.step += 1
        seen += config.batch_size
        running.append(diff_loss.item())
        if state.step % config.log_every == 0 or state.step == last:
            state.history.append({"step": state.step, "loss": float(np.mean(running)), "lr": lr_at(step, config),
                                  "grad_norm": float(grad_norm), "samples_per_s": seen / (time.perf_counter() - t0)})
            if running_cycle:
                state.history[-1]["cycle_loss"] = float(np.mean(running_cycle))
            if running_geo:
                state.history[-1].update(zip(("pos_loss", "vel_loss", "foot_loss"), np.mean(running_geo, 0).tolist()))
            running, running_cycle, running_geo = [], [], []
            bar.set_postfix(loss=f"{state.history[-1]['loss']:.4f}")
        bar.update(1)
        if out is not None and (state.step % save_every == 0 or state.step == last):
            save_checkpoint(out, _payload(state, config, model_config, dataset, encoder, gen, spatial, out_norm))
    bar.close()
    payload = _payload(state, config, model_config, dataset, encoder, gen, spatial, out_norm)
    if out is not None:
        save_checkpoint(out, payload)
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


def _payload(state: TrainState, config, model_config, dataset, encoder, gen, spatial, out_norm: Normalizer) -> dict:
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
