"""The Markdown before/after report of ``forktrack place`` (from its JSON report)."""

from __future__ import annotations


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def _m(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f} m"


def report_markdown(rep: dict, fig_dir: str) -> str:
    req, obj = rep["request"], rep["objective"]
    mode = f"add {req['add']}" if req.get("add") else f"{req['anchors']} anchors"
    lines = [
        f"# Anchor placement for {rep['scenario']}",
        "",
        f"Request: {mode} on `{req['mount']}` (height {req['height_m']} m), objective `{obj['name']}` "
        f"over the {obj['area']}, seed {req['seed']}; {rep['candidates']} candidate mounts, "
        f"{rep['evaluations']} layouts scored.",
        "",
        "## Objective (lower is better) and what it is made of",
        "",
        "| | objective | p95 error | mean error | covered (≥ 3 heard) | ≥ 4 LOS |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (("original", "original layout"), ("proposed", "proposed layout")):
        p = obj[f"{key}_parts"]
        lines.append(
            f"| {label} | {obj[key]:.4f} | {_m(p['p95_error_m'])} | {_m(p['mean_error_m'])} | "
            f"{_pct(p['fraction_covered'])} | {_pct(p['fraction_los_ge_4'])} |"
        )
    lines += ["", f"Greedy start: {obj['greedy']:.4f}; best after CMA-ES: {obj['best']:.4f}.", ""]
    lines += _selection_lines(rep.get("selection"))
    lines += [
        "## Floor maps (0.25 m cells, whole floor)",
        "",
        "| | anchors / 1000 m² | covered | ≥ 3 LOS | ≥ 4 LOS | CRLB p50 (covered) | total p95 (covered) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in ("original", "proposed"):
        s = rep["maps"][key]
        lines.append(
            f"| {key} | {s['anchors_per_1000_m2']:.1f} | {_pct(s['fraction_covered'])} | "
            f"{_pct(s['fraction_los_ge_3'])} | {_pct(s['fraction_los_ge_4'])} | "
            f"{_m(s['maps']['crlb'].get('covered_p50'))} | "
            f"{_m(s['maps']['total_error'].get('covered_p95'))} |"
        )
    lines += _validation_lines(rep.get("validation"))
    lines += ["", "## Anchors", "", "| id | x [m] | y [m] | z [m] |", "|---|---|---|---|"]
    lines += [f"| {a['id']} | {a['x']:.3f} | {a['y']:.3f} | {a['z']:.3f} |" for a in rep["anchors"]]
    lines += ["", "## Pictures", ""]
    names = (
        "layout",
        "original_total_error",
        "proposed_total_error",
        "original_anchors_los",
        "proposed_anchors_los",
    )
    lines += [f"![{name}]({fig_dir}/{name}.png)" for name in names]
    return "\n".join(lines) + "\n"


def _validation_lines(v: dict | None) -> list[str]:
    lines = ["", "## Validation by the filter", ""]
    if v is None:
        lines.append("Not run (`--validate-runs 0`): the layout is not judged.")
    else:
        lines += [
            f"{v['runs']} replays of the route per layout, configuration `{v['config']}`, seed {v['seed']} "
            "(paired: replay r of both layouts shares its actuation noise).",
            "",
            "| layout | MAE | 95 % CI | p95 |",
            "|---|---|---|---|",
        ]
        for key in ("original", "proposed"):
            s = v[key]
            lo, hi = s["mae_ci95_m"]
            lines.append(f"| {key} | {s['mae_m']:.3f} m | [{lo:.3f}, {hi:.3f}] m | {s['p95_m']:.3f} m |")
        lo, hi = v["difference_ci95_m"]
        lines += [
            "",
            f"MAE ratio proposed / original: **{v['mae_ratio']:.3f}**; paired difference "
            f"{v['mae_difference_m']:+.3f} m, 95 % CI [{lo:+.3f}, {hi:+.3f}] m → **{v['verdict']}**.",
        ]
    return lines


def _selection_lines(sel: dict | None) -> list[str]:
    if sel is None:
        return []
    lines = [
        "## Selection by a short campaign",
        "",
        f"The optimiser's best layout and its distinct runners-up, {sel['runs']} replays each, "
        f"configuration `{sel['config']}`, seed {sel['seed']} (paired); the lowest MAE is proposed "
        f"(rank {sel['chosen_rank']}).",
        "",
        "| rank | objective | MAE | new anchors (x, y, z) [m] |",
        "|---|---|---|---|",
    ]
    for r in sel["layouts"]:
        pts = "; ".join(f"({x:.2f}, {y:.2f}, {z:.2f})" for x, y, z in r["new_anchors"])
        mark = " **(chosen)**" if r["rank"] == sel["chosen_rank"] else ""
        mae = "diverged" if r["mae_m"] is None else f"{r['mae_m']:.3f} m"
        lines.append(f"| {r['rank']}{mark} | {r['objective']:.4f} | {mae} | {pts} |")
    return [*lines, ""]
