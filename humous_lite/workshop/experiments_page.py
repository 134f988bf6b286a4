"""``docs/experiments.md``'s record blocks, generated from the benchmarks' own JSON.

A benchmark prints one JSON object (``emit`` of ``benchmarks/benchlib.py``) that carries its command, the
date and the machine. Saved under ``docs/records/`` (``python benchmarks/bench_mdm.py >
docs/records/bench_mdm.json``), it is the source of a block of the page between two markers::

    <!-- record: bench_mdm.json -->
    ... written by `humous experiments-page` ...
    <!-- end record -->

so that a figure on the page is the figure the benchmark printed, with the command that reproduces it.
``humous experiments-page`` rewrites every block; ``--check`` only says which are stale (the test suite
runs it). Prose around the blocks is the author's and is never touched.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from ..atomic import write_text
from ..paths import REPO

PAGE = REPO / "docs" / "experiments.md"
RECORDS = REPO / "docs" / "records"
BLOCK = re.compile(r"(<!-- record: (?P<name>[\w.-]+\.json) -->\n)(?P<body>.*?)(<!-- end record -->)", re.S)


def _table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def _mdm(r: dict) -> str:
    rows = [[k.replace("_", " "), v.get("samples_per_s", ""), v.get("seconds", ""), f"{v['fraction_of_matmul']:.3f}"]
            for k, v in r.items() if isinstance(v, dict) and "fraction_of_matmul" in v]
    return (f"MDM, {r['parameters'] / 1e6:.2f} M parameters, {r['threads']} thread(s); shares of the {r['matmul_gflops_per_s']} GFLOP/s "
            "matmul rate the benchmark timed before its runs:\n\n"
            + _table(["measure", "training samples/s", "seconds", "share of the matmul rate"], rows))


def _control(r: dict) -> str:
    joints = r["settings"]
    rows = [[m, f"{s['avg_err']:.3f}", f"{s['traj_err_50cm']:.3f}", f"{s['foot_skating']:.3f}"]
            + [f"{s['per_joint_avg_err'][j]:.3f}" for j in joints] for m, s in r["summary"].items()]
    gains = [f"`{k[:-len('_avg_err_reduction')]}`: {v['gain']:+.1%} (95 % interval {v['ci95'][0]:+.1%} to {v['ci95'][1]:+.1%})"
             for k, v in r.items() if k.endswith("_avg_err_reduction")]
    text = (f"{r['samples_per_setting']} motions per setting, {r['sampler']}, CFG {r['cfg_scale']}, densities "
            f"{', '.join(map(str, r['densities']))}; average error in metres:\n\n"
            + _table(["model", "avg. error", "traj. error (50 cm)", "foot skating"] + [f"{j}" for j in joints], rows))
    return text + ("\n\nReduction of the average error against the reference (negative: a higher error), paired over the "
                   "same cases: " + "; ".join(gains) + "." if gains else "")


def _scene(r: dict) -> str:
    rows = [[name.replace("_", " "), f"{v['blocked_fraction']:.0%}", f"{v['seconds_median'] * 1000:.0f}",
             f"{v['seconds_max'] * 1000:.0f}", f"{v['cost_cells']:.1f}"] for name, v in r["astar"].items()]
    text = _table(["grid", "blocked", "A* median (ms)", "A* slowest (ms)", "path cost (cells)"], rows)
    c = r.get("chain")
    if c:
        text += (f"\n\nThe chain: {c['segments']} segments ({', '.join(map(str, c['segment_frames']))} frames), "
                 f"{c['refine_steps']} refinement iterations per segment, {c['transition_steps']} per transition; checks: "
                 + ", ".join(f"{k.replace('_', ' ')} {'yes' if v else '**no**'}" for k, v in c["checks"].items()) + ".")
    return text


def _guidance_scale(r: dict) -> str:
    ps, pb = r["per_sample"], r["per_batch"]
    rows = [[f"{d} %" if int(d) > 5 else d, f"{ps['avg_err_by_density'][d]:.3f}", f"{pb['avg_err_by_density'][d]:.3f}"]
            for d in ps["avg_err_by_density"]]
    rows.append(["**All** (the single joints)", f"**{ps['avg_err_all']:.3f}**", f"**{pb['avg_err_all']:.3f}**"])
    if ps["avg_err_all_at_once"] is not None:
        rows.append(["all joints at once", f"{ps['avg_err_all_at_once']:.3f}", f"{pb['avg_err_all_at_once']:.3f}"])
    return (f"OmniControl-lite on the {r['profile']} profile's {r['cases']} cases; average error in metres:\n\n"
            + _table(["keyframes", "scale per sample (OmniControl's)", "scale per batch"], rows))


def _refine_start(r: dict) -> str:
    rows = [[label, f"{v['hint_error']:.3f}", f"{v['distance_to_unrefined']:.3f}", f"{v['l_reg']:.1f}", f"{v['z_std']:.2f}",
             f"{v['z_corr_x_T']:.2f}", f"{v['r_precision']:.3f}", f"{v['foot_skating']:.3f}", f"{v['grad_reward_norm']:.3f}",
             f"{v['grad_reg_norm']:.3f}", f"{v['step_cosine_reward']:.2f}"] for label, v in r["starts"].items()]
    cfg = r["refine"]
    return (f"Every start of the refinement through `{r['model']}`, on the {r['profile']} profile's first {r['cases']} cases "
            f"(G: DDIM-{cfg['ddim_steps']}, CFG {cfg['cfg_scale']:g}; gamma {cfg['gamma']:g}, foot term {cfg['skate_weight']:g}). "
            "Hint error and distance in metres; L_reg's floor is 4 ln 2 = 2.77; the gradients are those of the reward and "
            "of gamma L_reg at the first iteration, the cosine that of Adam's first step with the reward's descent:\n\n"
            + _table(["start", "hint error of G(z)", "distance to unrefined", "L_reg", "z std", "corr. with x_T",
                      "R-precision", "foot skating", "|grad reward|", "|grad gamma L_reg|", "step cosine"], rows))


def _budget(r: dict) -> str:
    from ..evaluation.reports import budget_table  # lazy: the page's other renderers need no evaluation
    return (f"The budget curve on {r['points'][0]['cases']} cases (one per joint and density cell), "
            f"{r['workers'] or 'no'} Dask workers, code version {r['code_version']}; values are the single-joint cases' "
            "means with bootstrap 95 % intervals, cost the chunks' worker-seconds per motion:\n\n" + budget_table(r))


def _evaluation_speed(r: dict) -> str:
    """``bench_evaluation_speed.py --compile``: eager against ``torch.compile``."""
    c = r["compile"]
    rows = [[s["frames"], s["batch"], f"{s['eager']['seconds_per_sample_iteration']:.4f}",
             f"{s['compiled']['seconds_per_sample_iteration']:.4f}", f"{s['speedup']:.2f}x",
             f"{s['compiled']['first_call_seconds']:.1f}", f"{s['max_abs_difference_m']:.1e}"] for s in c["settings"]]
    k = c["chunk"]
    return ("The refinement through `spatial_cycle`, eager against `torch.compile` (inductor), seconds per "
            "sample-iteration with every sample running every iteration; the first call of the compiled model "
            "includes its compilation:\n\n"
            + _table(["frames", "batch", "eager (s)", "compiled (s)", "speed-up", "compiled first call (s)",
                      "largest difference (m)"], rows)
            + f"\n\nOne full-profile chunk (`ours`, {k['cases']} cases of up to {k['frames']} frames, {k['iterations']} "
            f"iterations, early stopping as in the evaluation), compilation included: eager {k['eager_seconds']} s, "
            f"compiled {k['compiled_seconds']} s ({k['speedup']:.2f}x), largest difference {k['max_abs_difference_m']:.1e} m "
            f"(the default needs at most {c['tolerance_m']:g} m and a speed-up): "
            + ("compiled kernels pay." if k["compile_pays"] else "eager stays the default."))


def _accelerator(r: dict) -> str:
    """``accelerator_check.py``: the branch trained for longer, screened, and the device's speed."""
    t, s, sr, ch = r["training"], r["screening"], r["sample_and_refine"], r["evaluation_chunk"]
    g = s["trained_vs_mdm_t2m_avg_err_reduction"]
    return (f"On {r['device_name']}: `spatial_cycle` trained for {t['steps']:,} steps ({t['times_shipped']}x the shipped "
            f"{t['shipped_steps']:,}) in {t['seconds'] / 60:.1f} min ({t['seconds_per_step'] * 1000:.1f} ms a step). The "
            f"screening set: text only {s['avg_err']['mdm_t2m']:.3f} m, the new branch alone {s['avg_err']['trained']:.3f} m, "
            f"a reduction of {g['gain']:+.1%} (95 % interval {g['ci95'][0]:+.1%} to {g['ci95'][1]:+.1%}; OmniControl's "
            f"branch alone: about 30 %). One batch of {sr['batch']}: DDIM-10 in {sr['sample_seconds']} s, the full "
            f"profile's refinement at {sr['sample_iterations_per_s']} sample-iterations/s; device against CPU, largest "
            f"difference {sr['device_vs_cpu_max_abs_difference_m']['sample']:.1e} m (sample). A full-profile chunk "
            f"({ch['cases']} cases, `ours`): {ch['seconds']} s, so about {ch['profile_minutes_if_every_chunk_took_this']} min "
            f"for the profile's {ch['profile_cases']} cases x {ch['refining_methods']} refining methods, one chunk at a time.")


#: benchmark script -> how its JSON becomes markdown
RENDERERS = {"bench_mdm.py": _mdm, "bench_control.py": _control, "bench_scene.py": _scene,
             "bench_omnicontrol_scale.py": _guidance_scale, "bench_refine_start.py": _refine_start,
             "budget": _budget, "bench_evaluation_speed.py": _evaluation_speed, "accelerator_check.py": _accelerator}


def render(record: dict) -> str:
    """The markdown of one record: its renderer's table, then the command, date and machine."""
    script = Path(record["command"].split()[1]).name
    if script not in RENDERERS:
        raise ValueError(f"record: no renderer for {script!r}; expected a record of one of {sorted(RENDERERS)}")
    m = record["machine"]
    where = (f"{m['cpus_usable']} of {m['cpu_count']} cores, torch {m['torch']}, {m['torch_threads']} thread(s), "
             f"float32 matmul {m['matmul_gflops_per_s']} GFLOP/s")
    return (RENDERERS[script](record) + f"\n\nCommand: `{record['command']}` (run {record['date']}; {where}).\n")


def rendered(page: str, records: Path = RECORDS) -> str:
    """``page`` with every record block rewritten from its JSON in ``records``."""
    def block(m: re.Match) -> str:
        path = records / m["name"]
        if not path.is_file():
            raise FileNotFoundError(f"{PAGE.name}: block {m['name']!r} has no record at {path}")
        return m.group(1) + render(json.loads(path.read_text())) + m.group(4)
    return BLOCK.sub(block, page)


def stale(page_path: Path = PAGE, records: Path = RECORDS) -> list[str]:
    """The names of the blocks whose text differs from what their record renders (empty: the page is current)."""
    page = page_path.read_text()
    new = rendered(page, records)
    old_blocks = {m["name"]: m["body"] for m in BLOCK.finditer(page)}
    return [m["name"] for m in BLOCK.finditer(new) if old_blocks.get(m["name"]) != m["body"]]


def update(page_path: Path = PAGE, records: Path = RECORDS) -> list[str]:
    """Rewrite the stale blocks in place (one atomic write); returns their names."""
    names = stale(page_path, records)
    if names:
        write_text(page_path, rendered(page_path.read_text(), records))
    return names
