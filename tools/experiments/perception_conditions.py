"""Perception accuracy by condition: recall and false detections by visible fraction and size.

``condition_report(perceived, fs)`` scores perceived feature vectors against a frame set's exact
ground truth (``sim_render.frameset.FrameSet``) the way the issue's targets are stated:

- ``ball_recall``: frames whose ball is at least half in view with a diameter >= 8 px, share
  perceived visible; ``ball_recall_cut``: the same for balls less than half in view;
- ``ball_false``: share of frames without a visible ball where a ball is perceived;
- ``goal_recall``: frames with both poles in view, share with the goal perceived;
  ``goal_false``: share of frames without a visible goal where one is perceived;
- ``errors``: median and p95 of |perceived - true| per feature (x1..x5) on frames where both
  are visible, and ``ball_centre_p95`` / ``ball_size_p95`` on balls at least half in view,
  ``ball_centre_p95_cut`` on balls less than half in view.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lfe_vision.features import FEATURE_NAMES

#: Smallest apparent diameter (px) at which the ball recall target applies.
MIN_RECALL_DIAMETER_PX = 8.0


def ball_fraction(fs: Any) -> np.ndarray:
    """Share of each frame's exact ball silhouette inside the image (0 when not in front)."""
    out = np.zeros(len(fs))
    for i, g in enumerate(fs.geometry):
        b = g.ball
        if bool(b.valid[0]):
            out[i] = float(b.visible_area[0] / (math.pi * b.semi_major[0] * b.semi_minor[0]))
    return out


def both_poles(fs: Any) -> np.ndarray:
    """Whether both poles of the goal are in view in each frame."""
    return np.array([bool(g.poles[0].visible[0] and g.poles[1].visible[0]) for g in fs.geometry])


def _share(hit: np.ndarray, where: np.ndarray) -> dict[str, float]:
    n = int(where.sum())
    return {"rate": float(hit[where].mean()) if n else float("nan"), "n": n}


def _p(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def condition_report(perceived: np.ndarray, fs: Any) -> dict[str, Any]:
    """The condition table of one perception's vectors (N, 5) on frame set ``fs``."""
    p = np.asarray(perceived, dtype=np.float64)
    t = fs.truth
    seen_ball, seen_goal = np.isfinite(p[:, 0]), np.isfinite(p[:, 2])
    frac = ball_fraction(fs)
    diameter = np.nan_to_num(t[:, 0], nan=0.0)
    whole = fs.ball_visible & (frac >= 0.5) & (diameter >= MIN_RECALL_DIAMETER_PX)
    cut = fs.ball_visible & (frac < 0.5)
    poles = both_poles(fs)
    errors = {}
    for k, name in enumerate(FEATURE_NAMES):
        both = np.isfinite(p[:, k]) & np.isfinite(t[:, k])
        e = np.abs(p[both, k] - t[both, k])
        errors[name] = {"n": int(len(e)), "median": _p(e, 50), "p95": _p(e, 95)}
    half = fs.ball_visible & (frac >= 0.5) & seen_ball
    cut_seen = cut & seen_ball
    return {
        "ball_recall": _share(seen_ball, whole),
        "ball_recall_cut": _share(seen_ball, cut),
        "ball_false": _share(seen_ball, ~fs.ball_visible),
        "goal_recall": _share(seen_goal, poles),
        "goal_false": _share(seen_goal, ~fs.goal_visible),
        "errors": errors,
        "ball_centre_p95": _p(np.abs(p[half, 1] - t[half, 1]), 95),
        "ball_size_p95": _p(np.abs(p[half, 0] - t[half, 0]), 95),
        "ball_centre_p95_cut": _p(np.abs(p[cut_seen, 1] - t[cut_seen, 1]), 95),
        "goal_pos_p95": _p(np.abs(p[poles & seen_goal, 3] - t[poles & seen_goal, 3]), 95),
    }


def _pct(share: dict[str, float]) -> str:
    rate = share["rate"]
    return (
        "-" if share["n"] == 0 or not math.isfinite(rate) else f"{100 * rate:.1f} % ({share['n']})"
    )


def _px(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


def presets_markdown(record: dict[str, Any]) -> str:
    """The per-preset tables of ``lfe bench perception --appearance all`` (its JSON record)."""
    from sim_render.presets import PRESET_NAMES

    rank = {name: i for i, name in enumerate(PRESET_NAMES)}
    presets = dict(sorted(record["presets"].items(), key=lambda kv: rank.get(kv[0], len(rank))))
    lines = [
        f"{record['frames']} frames per preset (seed {record['seed']}), pipeline and Hough "
        "baseline on the same frames in one run; rates with the number of frames they count "
        "in brackets.",
        "",
        "| preset | perception | ball recall | ball recall, < half in view | ball false | "
        "goal recall | goal false | ball centre p95 | ball size p95 | centre p95, < half | "
        "goal pos p95 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, rec in presets.items():
        for who, label in (("ours", "pipeline"), ("baseline", "baseline")):
            r = rec[who]
            lines.append(
                f"| {name} | {label} | {_pct(r['ball_recall'])} | {_pct(r['ball_recall_cut'])} | "
                f"{_pct(r['ball_false'])} | {_pct(r['goal_recall'])} | {_pct(r['goal_false'])} | "
                f"{_px(r['ball_centre_p95'])} | {_px(r['ball_size_p95'])} | "
                f"{_px(r['ball_centre_p95_cut'])} | {_px(r['goal_pos_p95'])} |"
            )
    lines += [
        "",
        "Feature errors of the pipeline, median / p95 (px; goal_orient unitless), frames where "
        "both the perceived and the true feature are visible:",
        "",
        "| preset | " + " | ".join(FEATURE_NAMES) + " |",
        "|---|" + "---:|" * len(FEATURE_NAMES),
    ]
    for name, rec in presets.items():
        cells = []
        for feat in FEATURE_NAMES:
            e = rec["ours"]["errors"][feat]
            digits = 3 if feat == "goal_orient" else 2
            cells.append(
                "-" if e["n"] == 0 else f"{e['median']:.{digits}f} / {e['p95']:.{digits}f}"
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Speed in the same run (frames/s; ratios to studio and to the baseline):",
        "",
        "| preset | pipeline | baseline | pipeline / baseline | pipeline / studio's | "
        "rendering | rendering / studio's | centre p95: baseline / pipeline |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, rec in presets.items():
        ours, base = rec["ours"]["ball_centre_p95"], rec["baseline"]["ball_centre_p95"]
        ratio = base / ours if ours > 0 and math.isfinite(base) else float("nan")
        lines.append(
            f"| {name} | {rec['fps']:.0f} | {rec['baseline_fps']:.0f} | "
            f"{rec['fps_vs_baseline']:.2f} | {rec['fps_vs_studio']:.2f} | "
            f"{rec['render_fps']:.0f} | {rec['render_vs_studio']:.2f} | {_px(ratio)} |"
        )
    return "\n".join(lines) + "\n"


def tuned_markdown(record: dict[str, Any]) -> str:
    """The default and the tuned config on each preset's held-out frames (``lfe tune`` JSON)."""
    from sim_render.presets import PRESET_NAMES

    rank = {name: i for i, name in enumerate(PRESET_NAMES)}
    held = dict(sorted(record["held_out"].items(), key=lambda kv: rank.get(kv[0], len(rank))))
    lines = [
        f"Tuned on {record['frames']} `{record.get('appearance', 'dataset')}` frames (seed "
        f"{record['seed']}): min_pole_aspect {record['min_pole_aspect']:g}, "
        f"min_crossbar_aspect {record['min_crossbar_aspect']:g}, ball_hsv "
        f"{_hsv(record['ball_hsv'])}, goal_hsv {_hsv(record['goal_hsv'])}{_floor(record)}. "
        "Scored on "
        f"{record['held_out_frames']} held-out frames per preset (seed "
        f"{record['held_out_seed']}); rates with the number of frames they count in brackets.",
        "",
        "| preset | config | ball recall | ball false | goal recall | goal false | "
        "ball centre p95 | ball size p95 | centre p95, < half | goal pos p95 |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, rec in held.items():
        for who in ("default", "tuned"):
            r = rec[who]
            lines.append(
                f"| {name} | {who} | {_pct(r['ball_recall'])} | {_pct(r['ball_false'])} | "
                f"{_pct(r['goal_recall'])} | {_pct(r['goal_false'])} | "
                f"{_px(r['ball_centre_p95'])} | {_px(r['ball_size_p95'])} | "
                f"{_px(r['ball_centre_p95_cut'])} | {_px(r['goal_pos_p95'])} |"
            )
    return "\n".join(lines) + "\n"


def _without_with(rec: dict[str, Any]) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """A ``--floor-only`` record's preset and its condition reports without and with priors."""
    name = rec["appearance"]
    return name, rec["held_out"][name]["default"], rec["held_out"][name]["tuned"]


def _vector(m: Any) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in m) + ")"


def floor_markdown(*records: dict[str, Any]) -> str:
    """The floor priors learned on each preset's own frames (``lfe tune --floor-only`` JSONs)."""
    first = records[0]
    lines = [
        f"The prior learned on {first['frames']} frames of each preset (seed {first['seed']}, "
        "no labels: the whole balls and poles the default config finds), then the default config "
        f"without and with it on {first['held_out_frames']} held-out frames of the same preset "
        f"(seed {first['held_out_seed']}); px, frames counted in brackets.",
        "",
        "| preset | spread of the prior | centre p95, < half: without | with | ball centre p95: "
        "without | with | ball size p95: without | with | ball recall, < half: without | with |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for rec in records:
        name, a, b = _without_with(rec)
        lines.append(
            f"| {name} | {rec['ball_floor_spread']:.3f} | {_px(a['ball_centre_p95_cut'])} "
            f"({a['ball_recall_cut']['n']}) | {_px(b['ball_centre_p95_cut'])} | "
            f"{_px(a['ball_centre_p95'])} | {_px(b['ball_centre_p95'])} | "
            f"{_px(a['ball_size_p95'])} | {_px(b['ball_size_p95'])} | "
            f"{_pct(a['ball_recall_cut'])} | {_pct(b['ball_recall_cut'])} |"
        )
    if all("pole_floor" in rec for rec in records):
        lines += [
            "",
            "Poles, the same frames: goal false detections (frames without a visible goal: "
            "mostly slivers of a pole whose axis is outside the image), recall and position "
            "p95 with both poles in view, without and with the priors.",
            "",
            "| preset | pole prior m | goal false: without | with | goal recall: without | "
            "with | goal pos p95: without | with |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for rec in records:
            name, a, b = _without_with(rec)
            prior = "none" if rec["pole_floor"] is None else _vector(rec["pole_floor"])
            lines.append(
                f"| {name} | {prior} | {_pct(a['goal_false'])} | {_pct(b['goal_false'])} | "
                f"{_pct(a['goal_recall'])} | {_pct(b['goal_recall'])} | "
                f"{_px(a['goal_pos_p95'])} | {_px(b['goal_pos_p95'])} |"
            )
    return "\n".join(lines) + "\n"


def _floor(record: dict[str, Any]) -> str:
    """The tuned floor prior of cut balls, as a clause of the caption (none before it existed)."""
    floor = record.get("ball_floor")
    if floor is None:
        return ", no floor prior"
    text = f", floor prior m = {_vector(floor)}, spread {record['ball_floor_spread']:.3f}"
    poles = record.get("pole_floor")
    if poles is not None:
        text += f", pole prior m = {_vector(poles)}"
    return text


def _hsv(box: dict[str, int]) -> str:
    return f"h {box['h_lo']}-{box['h_hi']}, s >= {box['s_min']}, v >= {box['v_min']}"


__all__ = [
    "MIN_RECALL_DIAMETER_PX",
    "ball_fraction",
    "both_poles",
    "condition_report",
    "presets_markdown",
    "presets_summary_markdown",
    "tuned_markdown",
    "tuned_summary_markdown",
]


#: The issue's accuracy targets on every preset: (what, field of the pipeline's record, at
#: least (True) or at most, the bound, as a percentage (True) or in px).
TARGETS = (
    ("ball recall", "ball_recall", True, 0.99, True),
    ("goal recall", "goal_recall", True, 0.99, True),
    ("ball false detections", "ball_false", False, 0.005, True),
    ("goal false detections", "goal_false", False, 0.005, True),
    ("ball centre p95", "ball_centre_p95", False, 1.5, False),
    ("ball size p95", "ball_size_p95", False, 1.5, False),
    ("goal position p95", "goal_pos_p95", False, 2.0, False),
    ("centre p95 of balls less than half in view", "ball_centre_p95_cut", False, 3.0, False),
)


def _target_clauses(reports: dict[str, dict[str, Any]]) -> tuple[list[str], list[str]]:
    """The issue's targets met on every preset, and those missed with where and by how much.

    ``reports``: one condition report (``condition_report``) per preset.
    """
    met, missed = [], []
    for what, key, at_least, bound, pct in TARGETS:
        failing = []
        for name, rep in reports.items():
            value = rep[key]
            value = value["rate"] if isinstance(value, dict) else value
            ok = math.isfinite(value) and (value >= bound if at_least else value <= bound)
            if not ok:
                failing.append(f"{name} {100 * value:.1f} %" if pct else f"{name} {value:.2f} px")
        limit = f"{'>=' if at_least else '<='} {100 * bound:g} %" if pct else f"<= {bound:g} px"
        (missed if failing else met).append(
            f"{what} {limit}" + (f" ({', '.join(failing)})" if failing else "")
        )
    return met, missed


def presets_summary_markdown(record: dict[str, Any]) -> str:
    """One sentence for the README: which accuracy targets every preset meets, which it misses."""
    met, missed = _target_clauses({name: rec["ours"] for name, rec in record["presets"].items()})
    n = len(record["presets"])
    return (
        f"Perception under the {n} appearance presets ({record['frames']} held-out frames each, "
        f"[docs/perception.md](docs/perception.md)) meets on every preset: {'; '.join(met)}; "
        f"and misses: {'; '.join(missed) or 'nothing'}. {_speed_sentence(record)}\n"
    )


#: The issue's speed targets on ``field``, as ratios measured in one run: (what, field, bound).
SPEED_TARGETS = (
    ("perception at >= 0.8x its rate on studio", "fps_vs_studio", 0.8),
    ("perception at >= 2x the baseline's rate", "fps_vs_baseline", 2.0),
    ("rendering at >= 0.4x studio's rate", "render_vs_studio", 0.4),
)


def _speed_sentence(record: dict[str, Any]) -> str:
    """The speed targets on field and the 3x accuracy over the baseline, met or missed."""
    field = record["presets"]["field"]
    parts = [
        f"{what} ({field[key]:.2f}x: {'met' if field[key] >= bound else 'missed'})"
        for what, key, bound in SPEED_TARGETS
    ]
    ratios = {
        name: rec["baseline"]["ball_centre_p95"] / rec["ours"]["ball_centre_p95"]
        for name, rec in record["presets"].items()
    }
    worst = min(ratios, key=ratios.get)
    accuracy = "met" if ratios[worst] >= 3.0 else "missed"
    return (
        f"On `field`, in the same run: {'; '.join(parts)}. Ball centre p95 at least 3x better "
        f"than the baseline's on every preset: {accuracy} (least on {worst}, "
        f"{ratios[worst]:.1f}x)."
    )


def tuned_summary_markdown(record: dict[str, Any]) -> str:
    """The same sentence for the config ``lfe tune`` fitted (``perception_tuned.json``)."""
    held = record["held_out"]
    met, missed = _target_clauses({name: rec["tuned"] for name, rec in held.items()})
    return (
        f"With the config `lfe tune --appearance {record['appearance']}` fits on "
        f"{record['frames']} of its frames (colour boxes, shape checks, and the floor and pole "
        f"priors it learns without labels), on the same held-out frames it meets on every "
        f"preset: {'; '.join(met) or 'nothing'}; and misses: {'; '.join(missed) or 'nothing'}.\n"
    )
