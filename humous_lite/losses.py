"""Differentiable terms on joints that training, refinement and guidance share.

:func:`safe_sqrt` (distances with a finite gradient at 0); :func:`planted_labels` (a motion's own contact
labels as constant weights); :func:`foot_contact_loss`, MDM's L_foot (Tevet et al. 2023): for feet 7, 10,
8, 11 and each real frame pair (t, t+1) of ``joints (B, N, 22, 3)``, the foot's speed weighted by the
contact label ``contact (B, N, 4)`` of frame t: a planted foot should not move. Who uses which form:
=================  ==========  ===========  ==============================================
caller             squared     horizontal   contact labels
=================  ==========  ===========  ==============================================
``train``          yes (MDM)   no (MDM)     the ground truth's, thresholded at 0.5
``refine``         no          yes          the estimate's own (:func:`planted_labels`)
``foot_guidance``  yes         yes          the estimate's own (:func:`planted_labels`)
=================  ==========  ===========  ==============================================
Why: the refinement's speed (m/s) is on the reward's scale, so a slow slide is not almost free; Polyak's
steps need the squared form; horizontal, as the foot-skating metric measures a slide.
"""
from __future__ import annotations

import torch

from .representation import FEATURE_BLOCKS
from .skeleton import CONTACT_JOINTS, FPS


def safe_sqrt(d2: torch.Tensor) -> torch.Tensor:
    """sqrt of squared distances whose gradient stays finite at 0 (sqrt's derivative there is infinite):
    the root is taken only where the distance is positive."""
    return torch.where(d2 > 0, torch.sqrt(d2.clamp_min(1e-30)), torch.zeros_like(d2))


def contact_labels(features: torch.Tensor) -> torch.Tensor:
    """The foot-contact channels 259..262 of *denormalised* features ``(B, N, 263) -> (B, N, 4)``."""
    return features[..., FEATURE_BLOCKS["foot_contacts"]]


def planted_labels(features: torch.Tensor) -> torch.Tensor:
    """A motion's own contact labels as the weights of its foot term: clamped to [0, 1] and detached, so that
    an optimiser cannot lower the term by switching the labels off instead of stopping the slide."""
    return contact_labels(features).detach().clamp(0, 1)


def foot_contact_loss(joints: torch.Tensor, contact: torch.Tensor, lengths, squared: bool = False,
                      horizontal: bool = True, reduction: str = "sample") -> torch.Tensor:
    """Contact-weighted foot speed, averaged over the real frame pairs and the four foot joints.

    ``squared``: (m/s)^2 instead of m/s. ``horizontal``: the x, z components only (y is up).
    ``reduction``: "sample" gives ``(B,)``, each sample over its own pairs; "batch" gives a scalar over
    every real pair of the batch (longer clips weigh more, as in MDM's training loss)."""
    feet = joints[..., list(CONTACT_JOINTS), :]
    if horizontal:
        feet = feet[..., [0, 2]]
    step = feet[:, 1:] - feet[:, :-1]
    d2 = (step ** 2).sum(-1)                                                # (B, N-1, 4) m^2 per frame^2
    speed = d2 * FPS ** 2 if squared else safe_sqrt(d2) * FPS                 # (m/s)^2 or m/s; planted: 0
    n = joints.shape[1]
    frames = torch.arange(n - 1, device=joints.device)[None]
    valid = (frames < (torch.as_tensor(lengths, device=joints.device)[:, None] - 1)).to(joints.dtype)
    weighted = contact[:, :-1] * speed * valid[..., None]
    if reduction == "sample":
        return weighted.sum((1, 2)) / (4 * valid.sum(1)).clamp_min(1)
    if reduction == "batch":
        return weighted.sum() / (4 * valid.sum()).clamp_min(1)
    raise ValueError(f"reduction: expected 'sample' or 'batch', got {reduction!r}")
