"""The physical probes pass on ground-truth motions of their family and fail on others."""
from collections import Counter

from humous_lite.data.synthetic import generate_motion
from humous_lite.evaluation.probes import family_of, probe


def test_probes_on_ground_truth_and_against_other_families():
    seen, passed, cross = Counter(), Counter(), Counter()
    for i in range(400):
        m = generate_motion(21, i)
        fam = family_of(m.labels, m.program)
        if fam is None:
            continue
        seen[fam] += 1
        passed[fam] += probe(fam, m.joints, m.labels)
        if fam in ("wave", "raise_arms", "sit", "crouch"):  # standing actions do not walk, run or jump
            cross["walk"] += probe("walk", m.joints, m.labels)
            cross["run"] += probe("run", m.joints, m.labels)
            cross["jump"] += probe("jump", m.joints, m.labels)
        if fam == "walk":
            cross["walk-as-run"] += probe("run", m.joints, m.labels)
            cross["walk-as-sit"] += probe("sit", m.joints, m.labels)
    assert len(seen) == 10, seen
    for fam in seen:
        assert passed[fam] >= 0.95 * seen[fam], (fam, passed[fam], seen[fam])
    assert sum(cross.values()) == 0, cross



def test_heldout_prompts_are_judgeable_and_not_template_captions():
    """benchmarks/heldout_prompts.json: every prompt has a probe family and valid side labels, every family has
    prompts, and no prompt is a caption the synthetic generator writes (its first 400 motions, all captions)."""
    import json
    from pathlib import Path

    from humous_lite.evaluation.probes import FAMILIES
    data = json.loads((Path(__file__).resolve().parents[1] / "benchmarks" / "heldout_prompts.json").read_text())
    prompts = data["prompts"]
    assert Counter(p["family"] for p in prompts).keys() == set(FAMILIES)
    sides = {"left_hand", "right_hand", "both_hands", "left_foot", "right_foot"}
    assert all(set(p.get("labels", [])) <= sides for p in prompts)
    generated = {c.text.lower().strip(". ") for i in range(400) for c in generate_motion(1, i).captions}
    words = lambda s: s.lower().strip(". ")
    assert not [p["text"] for p in prompts if words(p["text"]) in generated]
    assert len({words(p["text"]) for p in prompts}) == len(prompts)
