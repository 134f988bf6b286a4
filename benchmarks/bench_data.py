"""Speed of the data path, printed as JSON.

* generating 2,000 synthetic motions (joints and captions), and with their 263-d features;
* T (features -> joints) on a batch of 256 x 196 frames, with FLOPs counted against the machine's
  measured matrix-multiply rate.

    BENCH_MOTIONS=2000 python benchmarks/bench_data.py
"""
import os
import time

import torch

from benchlib import emit
from humous_lite.data.synthetic import generate_motion
from humous_lite.workshop.doctor import matmul_gflops
from humous_lite.representation import features_to_joints, joints_to_features


def timed(fn, repeat=1):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    n = int(os.environ.get("BENCH_MOTIONS", 2000))
    t_gen, motions = timed(lambda: [generate_motion(1, i) for i in range(n)])
    frames = sum(len(m.joints) for m in motions)
    t_feat, _ = timed(lambda: [joints_to_features(m.joints) for m in motions])

    torch.manual_seed(0)
    x = torch.randn(256, 196, 263) * 0.01
    features_to_joints(x)  # warm-up
    t_T, _ = timed(lambda: features_to_joints(x), repeat=5)
    xg = x.clone().requires_grad_(True)
    t_T_grad, _ = timed(lambda: features_to_joints(xg).sum().backward(), repeat=3)
    # T per frame: cumsum and trig of the heading, 2 rotations of 22 points (about 4 mul-adds each)
    flops_T = 256 * 196 * (22 * 2 * 4 * 2 + 40)
    emit({
        "threads": torch.get_num_threads(),
        "generate_motions": {"motions": n, "frames": frames, "seconds": round(t_gen, 2),
                             "ms_per_motion": round(1000 * t_gen / n, 2), "target_seconds": 60},
        "joints_to_features": {"motions": n, "seconds": round(t_feat, 2), "ms_per_motion": round(1000 * t_feat / n, 2)},
        "generate_plus_features_seconds": round(t_gen + t_feat, 2),
        "T_batch_256x196": {"forward_ms": round(1000 * t_T, 2), "forward_backward_ms": round(1000 * t_T_grad, 2),
                            "approx_flops": flops_T, "gflops_per_s": round(flops_T / t_T / 1e9, 2)},
        "matmul_1024_gflops_per_s": round(matmul_gflops(1024, repeat=5), 1),  # next to T's rate, same moment
    })


if __name__ == "__main__":
    main()
