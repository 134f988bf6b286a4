"""The shipped evaluator behind R-precision, multimodal distance, diversity and FID: sanity."""
import numpy as np
import pytest
import torch

from humous_lite.weights import zoo, recipes
from humous_lite.data.humanml3d import HumanML3D, collate
from humous_lite.metrics import diversity, frechet_distance, multimodal_distance, r_precision
from humous_lite.data.spec import resolve_data


@pytest.fixture(scope="module")
def embedded():
    ev = zoo.load_evaluator()
    ds = HumanML3D(resolve_data(ev.meta["train_config"]["data"]), "test", normalize=False, random_crop=False)
    batch = collate([ds[i] for i in range(len(ds))])
    feats, lengths = batch["motion"], batch["length"]
    with torch.no_grad():
        m = ev.embed_motion(ev.normalizer.normalize(feats) * batch["mask"][..., None], lengths)
        t = ev.embed_text(batch["caption"])
    return ev, feats, lengths, batch, m.numpy(), t.numpy()


def test_r_precision_of_real_motions(embedded):
    ev, feats, lengths, batch, m, t = embedded
    r = r_precision(t, m)
    print(f"\nreal test motions ({len(m)}): R-precision top-1/2/3 = {np.round(r, 3).tolist()}")
    assert r[2] >= 0.85, r
    shuffled = np.mean([r_precision(t[np.random.default_rng(s).permutation(len(t))], m, seed=s)[2] for s in range(5)])
    print(f"shuffled captions: top-3 {shuffled:.3f} (chance 3/32 = 0.094)")
    assert abs(shuffled - 3 / 32) < 0.05
    assert multimodal_distance(t, m) < multimodal_distance(t[np.roll(np.arange(len(t)), 1)], m)


@pytest.mark.slow
def test_fid_near_zero_for_real_and_growing_with_noise(embedded):
    """Two halves of the real test set are close; jitter on the joints (features recomputed, as for any
    generated motion) moves the set away, more with more jitter. Per-frame noise on the *features* barely
    registers (0.5 Std: +5 %), because the encoder averages over time: joint jitter is the corruption that
    matters, since it reaches every velocity channel."""
    from humous_lite.representation import features_to_joints
    ev, feats, lengths, batch, m, t = embedded
    half = len(m) // 2
    base = frechet_distance(m[:half], m[half:])
    joints = features_to_joints(feats)
    fids = []
    for sigma in (0.01, 0.03, 0.1):
        noisy = joints + sigma * torch.randn(joints.shape, generator=torch.Generator().manual_seed(0))
        with torch.no_grad():
            fids.append(frechet_distance(m[:half], ev.embed_joints(noisy, lengths).numpy()[half:]))
    print(f"\nFID real vs real (two halves of {len(m)}) {base:.4f}; joint jitter 1/3/10 cm: {np.round(fids, 4).tolist()}")
    assert base < 0.25 * fids[1] and fids[0] < fids[1] < fids[2]
    assert abs(frechet_distance(m, m)) < 1e-6
    assert 0 < diversity(m) <= 2.0


def test_evaluator_smoke_training_lowers_the_loss():
    _, payload = recipes.train_evaluator("smoke", progress=False)
    first, last = payload["history"][0]["loss"], payload["history"][-1]["loss"]
    assert last < first, (first, last)


def test_embed_joints_matches_features(embedded):
    """Joints in, features recomputed: the same embedding as from the stored features (a round trip)."""
    ev, feats, lengths, batch, m, t = embedded
    from humous_lite.representation import features_to_joints
    joints = features_to_joints(feats[:4])
    e = ev.embed_joints(joints, lengths[:4])  # one feature row fewer: the last frame has no velocity
    with torch.no_grad():
        direct = ev.embed_motion(ev.normalizer.normalize(feats[:4]) * batch["mask"][:4, :, None], lengths[:4])
    cos = (e * direct).sum(-1)
    assert (cos > 0.95).all(), cos
