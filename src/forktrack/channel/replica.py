"""Replica of the Kolakowski apartment: tracer classes vs the data set's labels (paper §3,
"Simulation Accuracy").

The floor plan of ``original/dataset_description.pdf`` is vector graphics: walls are grey strokes
6 pt wide, anchors red and tags green diamonds. :func:`apartment_plan` reads them from the PDF's
content streams (no PDF library needed), and maps drawing points to metres with the affine map
fitted (least squares) to the diamonds' centres and the positions in ``anchors.csv`` /
``tags.csv`` (≈ 52 pt per metre, y flipped; residuals reported). Wall thickness is the stroke
width in metres (≈ 0.12 m), wall height 2.6 m, tag and anchor at 1.0 m (the data set gives no
heights). Furniture is not in the plan, so links labelled NLOS because of furniture come out LOS.

:func:`class_confusion` traces every file's anchor–tag link and counts (label, tracer class), with
the paper's single bounce or with the paths beyond it (second-order reflections, diffraction:
:mod:`forktrack.scene.paths`); :func:`replica_comparison` adds the range errors.
"""

from __future__ import annotations

import csv
import re
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..streams import LINK_CLASS_NAMES
from .datasets import KOLAKOWSKI, KOLAKOWSKI_LABELS

KOLAKOWSKI_PREFIX = f"{KOLAKOWSKI}:"
#: EVK1000 carrier of the data set: DW1000 channel 2 (README), for the diffraction loss
REPLICA_FREQUENCY_HZ = 3.9936e9

WALL_RGB = b"0.501961 0.501961 0.501961 RG"
_NUM = rb"(-?\d+(?:\.\d+)?)"
_SEG = re.compile(
    rb"q (-?[\d.]+) 0 0 1 0 0 cm\n" + _NUM + b" " + _NUM + b" m " + _NUM + b" " + _NUM + b" l S"
)
_DIAMOND = re.compile(_NUM + b" " + _NUM + b" m " + _NUM + b" " + _NUM + b" l " + _NUM + b" " + _NUM + b" l")
ANCHOR_RGB, TAG_RGB = b"0.890196 0.101961 0.109804 rg", b"0.2 0.627451 0.172549 rg"


def _streams(pdf: Path) -> list[bytes]:
    raw = pdf.read_bytes()
    out = []
    for s in re.findall(rb"stream\r?\n(.*?)\r?\nendstream", raw, re.S):
        try:
            out.append(zlib.decompress(s))
        except zlib.error:
            continue
    return out


def _diamonds(stream: bytes) -> np.ndarray:
    """Centres (x, y) [pt] of the filled diamonds (top, right, bottom vertices → centre)."""
    pts = []
    for m in _DIAMOND.finditer(stream):
        x0, y0, _, _, x2, y2 = (float(v) for v in m.groups())
        if abs(x0 - x2) < 1e-3 and y0 > y2:
            pts.append((x0, 0.5 * (y0 + y2)))
    return np.unique(np.round(np.array(pts, dtype=float).reshape(-1, 2), 3), axis=0)


def _by_fill(stream: bytes) -> list[tuple[bytes, bytes]]:
    """(fill colour command, the drawing up to the next fill colour) pieces of a content stream."""
    marks = list(re.finditer(rb"[\d.]+ [\d.]+ [\d.]+ rg", stream))
    ends = [m.start() for m in marks[1:]] + [len(stream)] if marks else []
    return [(m.group(0), stream[m.end() : e]) for m, e in zip(marks, ends, strict=True)]


def _read_xy(path: Path) -> dict[int, tuple[float, float]]:
    with open(path, newline="") as f:
        return {int(r["location"]): (float(r["x"]), float(r["y"])) for r in csv.DictReader(f)}


def _match(sets_pt: list[np.ndarray], sets_m: list[dict[int, tuple[float, float]]], scale: float):
    """Pair every CSV position with a diamond. The map is first taken as x = x_pt/scale,
    y = −y_pt/scale plus an offset; the offset is chosen among the anchor-1-to-diamond candidates by
    the smallest total nearest-diamond distance (legend diamonds are then never picked)."""

    def rough(p: np.ndarray) -> np.ndarray:
        return np.c_[p[:, 0] / scale, -p[:, 1] / scale]

    m_all = [np.array([m[i] for i in sorted(m)]) for m in sets_m]
    best = None
    for cand in rough(sets_pt[0]):
        off = m_all[0][0] - cand
        cost = sum(np.min(np.hypot(*(rough(p)[:, None, :] + off - m[None]).T), axis=1).sum()
                   for p, m in zip(sets_pt, m_all, strict=True))  # fmt: skip
        if best is None or cost < best[0]:
            best = (cost, off)
    src, dst = [], []
    for p, m in zip(sets_pt, m_all, strict=True):
        r = rough(p) + best[1]
        src.append(p[[int(np.argmin(np.hypot(*(r - q).T))) for q in m]])
        dst.append(m)
    return np.vstack(src), np.vstack(dst)


def apartment_plan(root: str | Path) -> dict[str, Any]:
    """Walls [m] and the fitted pt → m map of the Kolakowski apartment (``root``: the data set)."""
    root = Path(root)
    pdf = root / "original" / "dataset_description.pdf"
    if not pdf.is_file():
        raise DataError("floor plan PDF not found", file=pdf)
    streams = _streams(pdf)
    segs: list[tuple] = []
    anchors_pt: list[np.ndarray] = []
    tags_pt: list[np.ndarray] = []
    for s in streams:
        w = re.search(rb"\n([\d.]+) w\n", s)
        if WALL_RGB in s and w and float(w.group(1)) >= 5.0:  # walls: 6 pt grey strokes
            width = float(w.group(1))
            for m in _SEG.finditer(s):
                sx, x0, y0, x1, y1 = (float(v) for v in m.groups())
                segs.append((sx * x0, y0, sx * x1, y1, width))
        for colour, chunk in _by_fill(s):
            if colour == ANCHOR_RGB:
                anchors_pt.append(_diamonds(chunk))
            elif colour == TAG_RGB:
                tags_pt.append(_diamonds(chunk))
    if not segs or not anchors_pt or not tags_pt:
        raise DataError("no walls / anchor and tag markers found in the floor plan", file=pdf)
    anchors_pt, tags_pt = (np.unique(np.vstack(p), axis=0) for p in (anchors_pt, tags_pt))
    anchors, tags = _read_xy(root / "original" / "anchors.csv"), _read_xy(root / "original" / "tags.csv")
    src, dst = _match([anchors_pt, tags_pt], [anchors, tags], 52.0)
    design = np.c_[src, np.ones(len(src))]
    coef, *_ = np.linalg.lstsq(design, dst, rcond=None)  # (3, 2): [x_pt, y_pt, 1] → [x_m, y_m]
    resid = np.hypot(*(design @ coef - dst).T)
    scale = float(np.sqrt(abs(np.linalg.det(coef[:2]))))
    walls = []
    for x0, y0, x1, y1, w in segs:
        (a, b) = np.array([[x0, y0, 1.0], [x1, y1, 1.0]]) @ coef
        if np.hypot(*(b - a)) > 1e-6:
            walls.append((*a, *b, w * scale, 2.6))
    return {"walls": walls, "anchors": anchors, "tags": tags, "pt_to_m": coef.tolist(),
            "fit_residual_max_m": float(resid.max()), "m_per_pt": scale}  # fmt: skip


def placements(root: Path) -> tuple[dict[int, tuple[int, int]], dict[int, str]]:
    """Per file id of the data set its (anchor, tag) locations, and its label (``labels.csv``)."""
    with open(root / "original" / "pairs.csv", newline="") as f:
        pairs = {
            int(r["file_number"]): (int(r["anchor_location"]), int(r["tag_location"]))
            for r in csv.DictReader(f)
        }
    with open(root / "original" / "labels.csv", newline="") as f:
        labels = {int(r["file_id"]): r["label"].strip() for r in csv.DictReader(f)}
    return pairs, labels


def class_confusion(
    root: str | Path, *, height_m: float = 1.0, max_bounces: int = 1, diffraction: bool = False,
    path_rule: str = "strongest",
) -> dict[str, Any]:  # fmt: skip
    """Trace every measured anchor–tag pair in the replica; confusion of label vs tracer class.
    ``max_bounces`` / ``diffraction`` / ``path_rule`` choose the tracer's indirect paths (``scene`` keys); the
    carrier is the data set's DW1000 channel 2 (:data:`REPLICA_FREQUENCY_HZ`)."""
    from ..scene import PathKind, build_scene, trace_links

    root = Path(root)
    plan = apartment_plan(root)
    scene = build_scene(plan["walls"])
    pairs, labels = placements(root)
    matrix = np.zeros((3, 4), dtype=int)  # rows: data-set label class, columns: tracer class
    links = []
    for fid in sorted(pairs):
        a, t = pairs[fid]
        tr = trace_links(
            scene, np.array([*plan["tags"][t], height_m]), np.array([[*plan["anchors"][a], height_m]]),
            max_bounces=max_bounces, diffraction=diffraction, frequency_hz=REPLICA_FREQUENCY_HZ,
            path_rule=path_rule,
        )  # fmt: skip
        c_true, c_sim = int(KOLAKOWSKI_LABELS[labels[fid]]), int(tr.link_class[0, 0])
        matrix[c_true, c_sim] += 1
        path, loss = float(tr.path_m[0, 0]), float(tr.loss_db[0, 0])
        links.append({
            "file_id": fid, "anchor_loc": a, "tag_loc": t, "tag_xy": list(plan["tags"][t]),
            "label": LINK_CLASS_NAMES[c_true], "tracer": LINK_CLASS_NAMES[c_sim],
            "path_kind": PathKind(int(tr.path_kind[0, 0])).name.lower(),
            "distance_m": float(tr.distance_m[0, 0]), "path_m": path if np.isfinite(path) else None,
            "crossed_m": float(tr.crossed_m[0, 0]),
            "loss_db": loss if np.isfinite(loss) else None,
        })  # fmt: skip
    return {
        "rows": list(LINK_CLASS_NAMES[:3]), "columns": list(LINK_CLASS_NAMES), "matrix": matrix.tolist(),
        "agreement": float(np.trace(matrix[:, :3]) / matrix.sum()), "links": links,
        "walls": len(plan["walls"]), "fit_residual_max_m": plan["fit_residual_max_m"],
        "tracer": {"max_bounces": max_bounces, "diffraction": diffraction, "path_rule": path_rule},
    }  # fmt: skip


def replica_comparison(
    root: str | Path, profile, *, seed: int = 0, groups: list[str] | None = None, conf: dict | None = None,
    table=None, **trace: Any,
) -> dict[str, Any]:  # fmt: skip
    """:func:`class_confusion` plus, for every placement with rangings (only those in ``groups``,
    ``"kolakowski:<file_id>"``, when given), as many simulated ranges (tracer class and path,
    ``profile``) as were measured; range errors r − d [m] (d the direct distance) compared per
    data-set label (KS, W₁; links the tracer puts OUT have no simulated ranges). ``trace``: the
    tracer settings of :func:`class_confusion` (``conf``, ``table``: its result and the data, when
    already at hand). A profile with ``link_offsets`` gets one persistent offset per placement from
    :func:`placement_field` (two-level model). Returns the JSON-ready summary and the per-label
    error samples (``_samples``; ``_by_link``: file id → (measured, simulated or None) errors)."""
    import copy

    from ..sensors.uwb import simulate_ranges
    from .datasets import read_kolakowski
    from .validate import compare

    conf = copy.deepcopy(conf) if conf is not None else class_confusion(root, **trace)
    table = table if table is not None else read_kolakowski(root)
    rng = np.random.default_rng(seed)
    field = placement_field(profile, conf["links"], seed)
    meas: dict[str, list] = {k: [] for k in LINK_CLASS_NAMES[:3]}
    sim: dict[str, list] = {k: [] for k in LINK_CLASS_NAMES[:3]}
    by_link: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
    for link in conf["links"]:
        group = f"{KOLAKOWSKI_PREFIX}{link['file_id']}"
        rows = table.group == group
        n = int(rows.sum())
        link["rangings"] = n
        if n == 0 or (groups is not None and group not in groups):
            continue
        e = table.error_m[rows]
        meas[link["label"]].append(e)
        link["measured_error_mean_m"], link["measured_error_std_m"] = float(e.mean()), float(e.std())
        by_link[link["file_id"]] = (e, None)
        c = LINK_CLASS_NAMES.index(link["tracer"])
        if c == 3:
            continue
        kw = {} if field is None else {"link_z": np.repeat(field[link["file_id"]][:, None, None], n, axis=1),
                                       "loss_db": np.full((n, 1), link["loss_db"] or 0.0)}  # fmt: skip
        s = simulate_ranges(np.arange(n, dtype=float), np.array([0]), np.full((n, 1), c),
                            np.full((n, 1), link["path_m"]), profile, rng, **kw)  # fmt: skip
        es = s.range_m - link["distance_m"]
        sim[link["label"]].append(es)
        by_link[link["file_id"]] = (e, es)
        link["simulated_error_mean_m"] = float(es.mean()) if es.size else None
        link["simulated_error_std_m"] = float(es.std()) if es.size else None
    cat = {k: (np.concatenate(v) if v else np.empty(0)) for k, v in meas.items()}
    cat_s = {k: (np.concatenate(v) if v else np.empty(0)) for k, v in sim.items()}
    conf["profile"] = profile.name
    conf["two_level"] = field is not None
    conf["compared_groups"] = "all" if groups is None else sorted(groups)
    conf["range_error_m"] = {k: compare(cat[k], cat_s[k]) for k in cat}
    return conf | {"_samples": (cat, cat_s), "_by_link": by_link}


def placement_field(profile, links: list[dict], seed: int) -> dict[int, np.ndarray] | None:
    """Per file id the (range, RSS) field values of its link (:class:`LinkField` per anchor
    location, at the tag's position), drawn from a child of ``seed`` (the ranging draws keep
    ``seed`` itself); None for profiles without ``link_offsets``."""
    from ..sensors.link_field import LinkField

    model = getattr(profile, "link_offsets", None)
    if model is None:
        return None
    n_anchors = 1 + max(int(k["anchor_loc"]) for k in links)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    f = LinkField(rng, n_anchors, model.correlation_m)
    return {k["file_id"]: f.at(np.array([k["tag_xy"]]), np.array([k["anchor_loc"]]))[:, 0, 0] for k in links}


def write_replica_figure(summaries: dict[str, dict[str, Any]], out_dir: Path) -> Path:
    """Measured vs simulated range-error distributions per label, one simulated box per entry of
    ``summaries`` (name → :func:`replica_comparison` result), side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = list(summaries.items())
    meas = runs[0][1]["_samples"][0]
    names = [k for k in meas if meas[k].size]
    width = len(runs) + 2
    fig, ax = plt.subplots(figsize=(3 + 2.2 * len(names) * (len(runs) + 1) / 2, 4.2))
    for i, k in enumerate(names):
        data = [meas[k]] + [s["_samples"][1][k] if s["_samples"][1][k].size else np.array([np.nan])
                            for _, s in runs]  # fmt: skip
        ax.boxplot(data, positions=[width * i + j for j in range(len(data))], widths=0.8, showfliers=False)
    label = " | ".join(["measured", *(n for n, _ in runs)])
    ax.set_xticks([width * i + 0.5 * len(runs) for i in range(len(names))], [f"{k}\n{label}" for k in names],
                  fontsize=7)  # fmt: skip
    profiles = ", ".join(sorted({s["profile"] for _, s in runs}))
    ax.set(ylabel="range error r − d [m]", title=f"Kolakowski apartment replica ({profiles})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p = Path(out_dir) / "replica_range_error.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
