"""Learning curves of every Table 1 method on one plot: success against search steps.

Each learned row of ``lfe reproduce``'s ``table1.json`` carries a ``curve``: a list of points
``{"search_steps", "success", ...}`` in order, where ``search_steps`` counts every control period
the robot acted while learning up to that point (trials, verification and coverage checks for the
builder; training and validation episodes for Q-learning and the peers) and ``success`` is the
greedy success from ``visible`` placements on exact features (the builder: its closed-loop
coverage starts after each level; the others: their validation placements). The builder's points
are its levels (``kind`` says which start placements, ``kept`` whether the level stayed);
the learners' points are their validation points. Builds with the paper's geometric stop
measured no closed-loop success per level: their one point (``final``) is their held-out
success on exact features at the end of the build.

``steps_to_reach`` answers the issue's question plainly: how many search steps each other
method needs before its curve first reaches the headline map's final success, as a multiple of
the headline's, or that it never does within its budget.
"""

from __future__ import annotations

from pathlib import Path

from lfe_vision.jsonfile import write_figure

#: Rows drawn as lines of points (learners) and as level markers (builders).
LEARNER_ROWS = ("previous", "ppo", "dqn")


def builder_curve(level_reports: list[dict]) -> list[dict]:
    """One point per builder level: cumulative search steps, the map's visible coverage."""
    total = 0
    points = []
    for rep in level_reports:
        total += int(rep["search_steps"])
        points.append(
            {
                "search_steps": total,
                "success": float(rep["coverage"]),
                "success_anywhere": float(rep.get("coverage_anywhere", 0.0)),
                "level": int(rep["level"]),
                "kind": rep.get("kind", "visible"),
                "kept": bool(rep.get("kept", True)),
            }
        )
    return points


def learner_curve(curve: list[list[float]]) -> list[dict]:
    """Points of a ``(training steps, success, validation periods so far)`` learning curve."""
    return [
        {
            "search_steps": int(steps) + int(periods),
            "success": float(success),
            "training_steps": int(steps),
        }
        for steps, success, periods in curve
    ]


def steps_to_reach(table: dict, reference: str = "default") -> dict[str, dict]:
    """For each other row with a curve: search steps to first reach ``reference``'s success.

    The target is the reference's last kept level's success. ``ratio`` is the steps needed
    over the reference's search steps (None when the curve never reaches the target).
    """
    rows = {r["method"]: r for r in table["rows"]}
    ref = rows.get(reference)
    if not ref or not ref.get("curve"):
        return {}
    kept = [p for p in ref["curve"] if p.get("kept", True)]
    target = kept[-1]["success"] if kept else ref["curve"][-1]["success"]
    out: dict[str, dict] = {}
    for key, row in rows.items():
        if key == reference or not row.get("curve"):
            continue
        hit = next((p for p in row["curve"] if p["success"] >= target), None)
        out[key] = {
            "target": target,
            "reached": hit is not None,
            "search_steps": hit["search_steps"] if hit else None,
            "ratio": hit["search_steps"] / ref["search_steps"] if hit else None,
            "best": max(p["success"] for p in row["curve"]),
            "budget": row["curve"][-1]["search_steps"],
        }
    return out


def reach_markdown(table: dict) -> str:
    """``steps_to_reach`` as sentences, for the docs (generated, never typed)."""
    rows = {r["method"]: r for r in table["rows"]}
    reach = steps_to_reach(table)
    if not reach:
        return ""
    target = next(iter(reach.values()))["target"]
    lines = [
        f"Steps to reach the headline map's success ({target:.0%} of its visible coverage "
        f"starts after its last kept level, {rows['default']['search_steps']:,} search steps), "
        "on each method's own curve:",
        "",
    ]
    for key, r in reach.items():
        label = rows[key]["label"]
        if r["reached"]:
            lines.append(
                f"- {label}: reaches it after {r['search_steps']:,} search steps, "
                f"{r['ratio']:.2f}x the headline's."
            )
        else:
            lines.append(
                f"- {label}: does not reach it within {r['budget']:,} search steps "
                f"(best point {r['best']:.0%})."
            )
    return "\n".join(lines) + "\n"


def plot_report_curves(table: dict, path: str | Path) -> Path:
    """Every row's report-set curve (``report_curve``), ``visible`` and ``anywhere`` panels.

    One colour per row; a seeded row draws each further seed as a thin line of its colour.
    Builder levels are points (hollow: not kept); the rule alone is a dashed line.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), dpi=100, sharex=True)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.1, top=0.9, wspace=0.12)
    drawn = [row for row in table["rows"] if row.get("report_curve")]
    rule = next((r for r in table["rows"] if r["method"] == "rule"), None)
    for ax, kind in zip(axes, ("visible", "anywhere"), strict=True):
        for i, row in enumerate(drawn):
            colour = f"C{i % 10}"
            extra = [s["report_curve"] for s in row.get("seeds", [])[1:] if s.get("report_curve")]
            for k, curve in enumerate([row["report_curve"], *extra]):
                x = [max(p["search_steps"], 1) for p in curve]
                y = [100 * p[kind] for p in curve]
                label = None
                if k == 0:
                    label = row["label"] + (f" ({1 + len(extra)} seeds)" if extra else "")
                ax.plot(x, y, "-", color=colour, lw=1.6 if k == 0 else 0.7,
                        alpha=1.0 if k == 0 else 0.6, label=label)  # fmt: skip
                if "level" in curve[0]:
                    kept = [j for j, p in enumerate(curve) if p.get("kept", True)]
                    dropped = [j for j, p in enumerate(curve) if not p.get("kept", True)]
                    ax.plot([x[j] for j in kept], [y[j] for j in kept], "o", color=colour,
                            ms=4 if k else 5)  # fmt: skip
                    ax.plot([x[j] for j in dropped], [y[j] for j in dropped], "o", mfc="none",
                            color=colour, ms=4 if k else 5)  # fmt: skip
        if rule and rule.get(f"exact_{kind}"):
            rate = 100 * rule[f"exact_{kind}"]["success_rate"]
            ax.axhline(rate, color="k", ls="--", lw=0.8)
            ax.text(0.01, rate + 1.2, "line_up rule alone (held-out placements)", fontsize=7,
                    transform=ax.get_yaxis_transform())  # fmt: skip
        ax.set_xscale("log")
        ax.set_ylim(0, 100)
        ax.set_title(f"from `{kind}` placements", fontsize=9)
        ax.set_xlabel("search steps (control periods acted while learning, log scale)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("success on the report set, exact features (%)")
    axes[0].legend(fontsize=6.5, loc="lower right")
    fig.suptitle(
        f"Learning curves on the report set, scale {table['scale']['name']} (points: builder "
        "levels, hollow: not kept; thin lines: further seeds)",
        fontsize=9,
    )
    path = write_figure(fig, path)
    plt.close(fig)
    return path


def plot_learning_curves(table: dict, path: str | Path) -> Path:
    """The learning-curve plot (PNG): from the report set when the table has it.

    Tables without report-set curves (older runs) draw each row's own curve on one log-x plot;
    builder levels as points, the rule as a line.
    """
    if any(row.get("report_curve") for row in table["rows"]):
        return plot_report_curves(table, path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
    drawn = [row for row in table["rows"] if row.get("curve")]
    for i, row in enumerate(drawn):
        curve = row["curve"]
        x = [max(p["search_steps"], 1) for p in curve]
        y = [100 * p["success"] for p in curve]
        colour = f"C{i % 10}"
        if row["method"] in LEARNER_ROWS:
            ax.plot(x, y, "-", color=colour, lw=1.6, label=row["label"])
        elif curve[-1].get("final"):
            ax.plot(x, y, "s", color=colour, ms=6, label=row["label"] + " (end of build)")
        else:
            ax.plot(x, y, ":", color=colour, lw=0.8)
            kept = [k for k, p in enumerate(curve) if p.get("kept", True)]
            dropped = [k for k, p in enumerate(curve) if not p.get("kept", True)]
            ax.plot(
                [x[k] for k in kept], [y[k] for k in kept], "o", color=colour, ms=5,
                label=row["label"] + " (levels)",
            )  # fmt: skip
            if dropped:
                ax.plot([x[k] for k in dropped], [y[k] for k in dropped], "o", mfc="none",
                        color=colour, ms=5)  # fmt: skip
    ax.set_xscale("log")
    ax.set_ylim(0, 100)
    for row in table["rows"]:
        if row["method"] == "rule" and row.get("exact_visible"):
            rate = 100 * row["exact_visible"]["success_rate"]
            ax.axhline(rate, color="k", ls="--", lw=0.8)
            ax.text(ax.get_xlim()[0] * 1.15, rate + 1.2, "line_up rule alone (no search)",
                    fontsize=8)  # fmt: skip
    ax.set_xlabel("search steps (control periods acted while learning, log scale)")
    ax.set_ylabel("greedy success from visible placements, exact features (%)")
    ax.set_title(
        f"Learning curves, scale {table['scale']['name']} (circles: builder levels, hollow: "
        "not kept; squares: end of a build)",
        fontsize=9,
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = write_figure(fig, path)
    plt.close(fig)
    return path


def curve_rows(table: dict) -> list[str]:
    """Methods with a curve, in table order (what the plot draws)."""
    return [r["method"] for r in table["rows"] if r.get("curve")]
