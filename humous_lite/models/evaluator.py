"""Contrastive text and motion encoders for the evaluation metrics (in the spirit of Guo et al. 2022).

HumanML3D's evaluator (Guo et al.: convolutions and a GRU over the features, a GRU over word vectors,
a contrastive hinge loss) defines the R-precision, multimodal distance, diversity and FID of the paper's
tables. It is trained on real HumanML3D, so we train a small one on the synthetic training split:

    features (B, N, 263), normalised --Linear--> + positional encoding --> 2 encoder layers (padding masked)
        --> mean over the real frames --> Linear --> unit vector (B, 128)
    caption --frozen all-MiniLM-L6-v2--> (B, 384) --MLP--> unit vector (B, 128)

trained with CLIP's symmetric InfoNCE loss (Radford et al. 2021) with a learned temperature.
Embeddings are unit vectors, so distances lie in [0, 2]: the scale of our multimodal distance, diversity
and FID is not Guo's (the paper's diversity is about 9.5); only comparisons between methods carry over.
Motions are normalised with the evaluator's own Mean/Std, whatever model generated them.
"""
from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from ..weights.io import load_checkpoint, load_error, save_checkpoint
from ..data.humanml3d import HumanML3D
from ..data.spec import resolve_data
from .mdm import sinusoidal_table
from ..representation import FEATURE_DIM, Normalizer, joints_to_features
from ..schedules import warmup_cosine
from ..text import SentenceEncoder


@dataclass
class EvaluatorConfig:
    d_model: int = 128
    num_layers: int = 2
    num_heads: int = 4
    ff_size: int = 256
    dropout: float = 0.1
    embed_dim: int = 128
    text_dim: int = 384
    max_frames: int = 196

    def to_dict(self):
        return asdict(self)


@dataclass
class EvaluatorTrainConfig:
    data: str = "synthetic:2000:1"
    steps: int = 1500
    batch_size: int = 64
    lr: float = 5e-4
    warmup: int = 100
    weight_decay: float = 0.01
    seed: int = 0

    def to_dict(self):
        return asdict(self)


class MotionEncoder(nn.Module):
    def __init__(self, c: EvaluatorConfig):
        super().__init__()
        self.input_proj = nn.Linear(FEATURE_DIM, c.d_model)
        self.register_buffer("pos_table", sinusoidal_table(c.max_frames, c.d_model), persistent=False)
        layer = nn.TransformerEncoderLayer(c.d_model, c.num_heads, c.ff_size, c.dropout, activation="gelu", batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, c.num_layers, enable_nested_tensor=False)
        self.out = nn.Linear(c.d_model, c.embed_dim)

    def forward(self, motion: torch.Tensor, lengths) -> torch.Tensor:
        """``motion (B, N, 263)`` normalised features, ``lengths (B,)`` -> unit embeddings ``(B, E)``."""
        b, n, _ = motion.shape
        lengths = torch.as_tensor(lengths, device=motion.device)
        valid = torch.arange(n, device=motion.device)[None] < lengths[:, None]
        h = self.input_proj(motion) + self.pos_table[:n]
        h = self.encoder(h, src_key_padding_mask=~valid)
        pooled = (h * valid[..., None]).sum(1) / valid.sum(1, keepdim=True).clamp_min(1)
        return nn.functional.normalize(self.out(pooled), dim=-1)


class Evaluator(nn.Module):
    """``embed_motion`` and ``embed_text`` map into one space where matching pairs are close."""

    def __init__(self, config: EvaluatorConfig = EvaluatorConfig(), normalizer: Normalizer | None = None):
        super().__init__()
        self.config = config
        self.motion = MotionEncoder(config)
        self.text = nn.Sequential(nn.Linear(config.text_dim, 256), nn.GELU(), nn.Linear(256, config.embed_dim))
        self.logit_scale = nn.Parameter(torch.tensor(float(np.log(1 / 0.07))))
        self.normalizer = normalizer

    def sentence_encoder(self):
        """The frozen MiniLM (kept out of the module tree: it is not part of the evaluator's weights)."""
        if self.__dict__.get("_sentence") is None:
            self.__dict__["_sentence"] = SentenceEncoder()
        return self.__dict__["_sentence"]

    def embed_text(self, captions: list[str]) -> torch.Tensor:
        return nn.functional.normalize(self.text(self.sentence_encoder().encode(list(captions))), dim=-1)

    def embed_motion(self, motion: torch.Tensor, lengths, normalized: bool = True) -> torch.Tensor:
        """Embeddings of motions given as features ``(B, N, 263)``: normalised with *this* evaluator's
        Mean/Std (``normalized=True``) or raw HumanML3D features (``normalized=False``)."""
        if motion.ndim != 3 or motion.shape[-1] != FEATURE_DIM:
            raise ValueError(f"motion: expected features of shape (B, N, {FEATURE_DIM}), got {tuple(motion.shape)}")
        if not normalized:
            motion = self.normalizer.normalize(motion)
        n = motion.shape[1]
        if n > self.config.max_frames:
            raise ValueError(f"motion: expected at most {self.config.max_frames} frames, got {n}")
        mask = (torch.arange(n)[None] < torch.as_tensor(lengths)[:, None])[..., None]
        return self.motion(motion * mask, lengths)

    def embed_joints(self, joints, lengths) -> torch.Tensor:
        """Embeddings of global joints ``(B, N, 22, 3)`` (numpy or torch): recomputes the features first."""
        j = np.asarray(joints.detach().cpu() if hasattr(joints, "detach") else joints, dtype=np.float64)
        lengths = [int(v) for v in lengths]
        n = max(lengths) - 1
        feats = np.zeros((len(j), n, FEATURE_DIM), dtype=np.float32)
        for i, length in enumerate(lengths):
            feats[i, :length - 1] = joints_to_features(j[i, :length])
        return self.embed_motion(torch.as_tensor(feats), [v - 1 for v in lengths], normalized=False)


def contrastive_loss(text_emb: torch.Tensor, motion_emb: torch.Tensor, logit_scale: torch.Tensor) -> torch.Tensor:
    """CLIP's symmetric InfoNCE over a batch of matching pairs (row i of each is a pair)."""
    logits = logit_scale.exp().clamp(max=100) * text_emb @ motion_emb.T
    target = torch.arange(len(logits), device=logits.device)
    return 0.5 * (nn.functional.cross_entropy(logits, target) + nn.functional.cross_entropy(logits.T, target))


def lr_warmup_times_cosine(step: int, config: EvaluatorTrainConfig) -> float:
    """Motion DNO's schedule (``schedules.warmup_cosine``, cosine from the start), as the refinement uses."""
    return warmup_cosine(step, config.steps, config.warmup, config.lr, cosine_from="start")


def train_evaluator(config: EvaluatorTrainConfig = EvaluatorTrainConfig(), model_config: EvaluatorConfig = EvaluatorConfig(),
                    progress: bool = True) -> tuple[Evaluator, dict]:
    """Train the evaluator on the training split of ``config.data``; returns the model and a payload."""
    root = resolve_data(config.data)
    ds = HumanML3D(root, "train", seed=config.seed)
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    model = Evaluator(model_config, ds.normalizer)
    enc = model.sentence_encoder()
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    order = np.argsort([len(e.features) for e in ds.entries], kind="stable")
    history, t0 = [], time.time()
    model.train()
    for step in tqdm(range(config.steps), desc="evaluator", disable=not progress):
        ds.set_epoch(step)
        # a window of clips of similar length, cropped to the longest (as in train.py)
        start = int(torch.randint(0, max(len(order) - config.batch_size, 1), (1,), generator=gen))
        idx = order[start:start + config.batch_size]
        items = [ds[int(i)] for i in idx]
        n = max(it["length"] for it in items)
        motion = torch.stack([it["motion"][:n] for it in items])
        lengths = torch.tensor([it["length"] for it in items])
        text = enc.encode([it["caption"] for it in items])
        lr = lr_warmup_times_cosine(step, config)
        for g in opt.param_groups:
            g["lr"] = lr
        t_emb = nn.functional.normalize(model.text(text), dim=-1)
        m_emb = model.motion(motion, lengths)
        loss = contrastive_loss(t_emb, m_emb, model.logit_scale)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        if step % 25 == 0 or step == config.steps - 1:
            history.append({"step": step, "loss": loss.item(), "temperature": float(1 / model.logit_scale.detach().exp())})
    model.eval()
    payload = {"kind": "evaluator", "weights": {k: v.half() if v.is_floating_point() else v for k, v in model.state_dict().items()},
               "model_config": model_config.to_dict(), "train_config": config.to_dict(),
               "mean": ds.normalizer.mean, "std": ds.normalizer.std, "history": history,
               "seconds": round(time.time() - t0, 1)}
    return model, payload


def save_evaluator(payload: dict, path: str | os.PathLike) -> Path:
    path = Path(path)
    save_checkpoint(path, payload)  # temporary file, then rename
    return path


def load_evaluator(path: str | os.PathLike, sha256: str | None = None) -> Evaluator:
    """An evaluator file (weights only, sha256 checked; see ``checkpoints``); any other payload is refused
    with one line naming ``path``."""
    ck = load_checkpoint(path, sha256=sha256)
    expected = "an evaluator checkpoint (kind 'evaluator', with weights, model_config, mean and std)"
    if not isinstance(ck, dict):
        raise ValueError(f"path: expected {expected}, got {path} holding a {type(ck).__name__}")
    if ck.get("kind") != "evaluator":
        raise ValueError(f"path: expected {expected}, got {path} of kind {ck.get('kind')!r}"
                         + ("; load a model with zoo.load(path=...)" if "model_config" in ck else ""))
    missing = [k for k in ("weights", "model_config", "mean", "std") if k not in ck]
    if missing or not isinstance(ck["weights"], dict) or not isinstance(ck["model_config"], dict):
        raise ValueError(f"path: expected {expected}, got {path} "
                         + (f"without {missing}" if missing else "whose weights or model_config is not a dict"))
    try:
        model = Evaluator(EvaluatorConfig(**ck["model_config"]), Normalizer(ck["mean"], ck["std"]))
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["weights"].items()})
    except (TypeError, ValueError, KeyError, RuntimeError, AttributeError) as e:
        raise ValueError(f"path: expected {path} to describe a loadable evaluator, got weights or settings that do not "
                         f"fit ({load_error(e)})") from None
    model.eval()
    model.meta = {k: ck[k] for k in ("train_config", "history", "seconds") if k in ck}
    return model
