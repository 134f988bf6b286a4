"""Text adherence on prompts worded unlike the caption templates, against template captions, as JSON.

``benchmarks/heldout_prompts.json`` holds prompts written independently of the synthetic generator's
templates (other verbs, sentence shapes and word orders), each with the probe family that judges it
(``humous_lite.evaluation.probes``). Every held-out prompt is sampled ``--repeats`` times at its family's median
template length; the template side is the single-action test captions of the checkpoint's own data
(``probes.probe_cases``), each at its real length. Pass rates are averaged per family first, so every family
weighs the same on both sides; ``ratio`` is the held-out rate over the template rate (the workshop target:
at least 0.85).

    python benchmarks/bench_prompts.py [--checkpoint PATH] [--steps 50] [--cfg-scale 2.5] [--repeats 4]
"""
import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from benchlib import add_model_argument, emit, model_from_args, model_label
from humous_lite.evaluation.probes import probe, probe_cases
from humous_lite.sampling.setup import CFG_SCALE

PROMPTS = Path(__file__).with_name("heldout_prompts.json")


def probe_samples(model, items, steps, cfg_scale, seed, batch):
    """items: (family, text, labels, length); returns one probe verdict per item."""
    out = []
    for i in range(0, len(items), batch):
        chunk = items[i:i + batch]
        _, joints = model.sample([c[1] for c in chunk], [c[3] for c in chunk], steps=steps, cfg_scale=cfg_scale,
                                 seed=seed + i)
        out += [bool(probe(fam, j[:n], labels)) for (fam, _, labels, n), j in zip(chunk, joints.numpy())]
    return out


def by_key(items, verdicts, key):
    groups = defaultdict(list)
    for item, v in zip(items, verdicts):
        groups[item[key]].append(v)
    return groups


def main():
    ap = argparse.ArgumentParser()
    add_model_argument(ap, "mdm_t2m")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--cfg-scale", type=float, default=CFG_SCALE)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--limit", type=int, default=160, help="template test captions")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    model = model_from_args(args)
    t0 = time.time()
    cases = probe_cases(model.meta["train_config"]["data"], limit=args.limit, max_frames=196)
    template = [(c["family"], c["caption"], c["labels"], c["length"]) for c in cases]
    median = {f: int(np.median([c[3] for c in template if c[0] == f])) // 4 * 4 for f in {c[0] for c in template}}
    prompts = json.loads(PROMPTS.read_text())["prompts"]
    missing = sorted({p["family"] for p in prompts} - set(median))
    if missing:
        raise SystemExit(f"--limit: no template test caption of the families {missing}; raise --limit")
    heldout = [(p["family"], p["text"], frozenset([p["family"], *p.get("labels", [])]), median[p["family"]])
               for p in prompts for _ in range(args.repeats)]
    v_t = probe_samples(model, template, args.steps, args.cfg_scale, args.seed, args.batch)
    v_h = probe_samples(model, heldout, args.steps, args.cfg_scale, args.seed + 10_000, args.batch)
    got_t, got_h = by_key(template, v_t, 0), by_key(heldout, v_h, 0)
    families = sorted(set(got_t) & set(got_h))
    per_family = {f: {"template": round(float(np.mean(got_t[f])), 3), "template_n": len(got_t[f]),
                      "heldout": round(float(np.mean(got_h[f])), 3), "heldout_n": len(got_h[f])} for f in families}
    rate_t = float(np.mean([per_family[f]["template"] for f in families]))
    rate_h = float(np.mean([per_family[f]["heldout"] for f in families]))
    per_prompt = {text: round(float(np.mean(v)), 2) for text, v in by_key(heldout, v_h, 1).items()}
    out = {"checkpoint": model_label(args), "sampler": f"DDIM-{args.steps}", "cfg_scale": args.cfg_scale,
           "repeats": args.repeats, "template_rate": round(rate_t, 3), "heldout_rate": round(rate_h, 3),
           "ratio": round(rate_h / max(rate_t, 1e-9), 3), "per_family": per_family, "per_prompt": per_prompt,
           "seconds": round(time.time() - t0, 1)}
    emit(out)


if __name__ == "__main__":
    main()
