"""What ``lfe robustness`` reports: its Markdown tables, the comparison with Table 1, its plots.

Everything here reads the report ``robustness.robustness`` returns (``robustness.json``).
"""

from __future__ import annotations

from pathlib import Path

from lfe_vision.jsonfile import (
    write_figure,
)


def format_rate(cell: dict) -> str:
    """A cell's success rate with its 95 % interval: ``86.0 % (81.6-89.5)``."""
    lo, hi = cell["ci95"]
    return f"{100 * cell['success_rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})"


def _shares(cell: dict) -> str:
    if cell.get("state_share") is None:
        return "-"
    return f"{cell['state_share']:.2f} / {cell['hold_share']:.2f} / {cell['fallback_share']:.2f}"


def base_markdown(report: dict) -> str:
    """The base level of a ``robustness`` report: its settings and one row per method line."""
    lines = report["lines"]
    out = [
        f"Success rate (95 % Wilson interval) from the same seeded held-out `visible` placements "
        f"(seed {report['seed']}); {report['episodes']} episodes per cell, "
        f"{report['base_episodes']} at the base level. Base level (the other disturbances): "
        + ", ".join(f"{k}={v}" for k, v in report["base"].items())
        + ".",
        "",
    ]
    base = report["base_level"]
    out += [
        "| method / perception | success at the base level (95 % CI) | episodes | "
        "periods state / hold / rule |",
        "|---|---:|---:|---|",
    ]
    for ln in lines:
        cell = base[ln]
        out.append(f"| {ln} | {format_rate(cell)} | {cell['episodes']} | {_shares(cell)} |")
    out += ["", "Periods: shares of control periods whose action a state, a map-derived hold or "
            "a hand-written rule chose."]  # fmt: skip
    if report.get("policy_config"):
        out.append(f"Policy config: {report['policy_config']}.")
    return "\n".join(out) + "\n"


#: Method names of ``lfe robustness --methods`` -> their Table 1 rows (``proposed`` is the map).
TABLE1_ROWS = {"proposed": "default", "qlearn": "previous", "ppo": "ppo", "dqn": "dqn"}
_NAMES = {"proposed": "the learned map", "qlearn": "Q-learning", "ppo": "PPO", "dqn": "DQN"}


def against_table1_markdown(report: dict, table: dict) -> str:
    """What the base level's disturbances cost each method, against Table 1's vision rows.

    Both runs start from the same held-out ``visible`` placements (the protocol's seed); only
    the raw-perception lines whose method has a Table 1 row are compared.
    """
    rows = {r["method"]: r for r in table["rows"]}
    base = report["base_level"]
    pairs = []  # (method, Table 1 success, base-level cell)
    for line in report["lines"]:
        method, _, variant = line.partition("/")
        key = TABLE1_ROWS.get(method)
        if variant == "raw" and key in rows:
            pairs.append((method, rows[key]["vision_visible"]["success_rate"], base[line]))
    if not pairs:
        return ""

    def pct(x: float) -> str:
        return f"{100 * x:.1f} %"

    each = [
        f"{_NAMES.get(m, m)} {100 * (t - c['success_rate']):.1f} points "
        f"({pct(t)} to {pct(c['success_rate'])})"
        for m, t, c in pairs
    ]
    costs = each[0] if len(each) == 1 else ", ".join(each[:-1]) + " and " + each[-1]
    out = [
        "Against Table 1's vision rows from the same placements (no disturbances beyond the "
        f"scene's own), the base level's disturbances cost {costs}."
    ]
    best = max(pairs, key=lambda p: p[2]["success_rate"])
    mapped = next((p for p in pairs if p[0] == "proposed"), None)
    if mapped is not None and best[0] != "proposed":
        lo, hi = best[2]["ci95"]
        mlo, mhi = mapped[2]["ci95"]
        overlap = lo <= mhi and mlo <= hi
        out.append(
            f"Under them {_NAMES.get(best[0], best[0])} scores above the learned map "
            f"({pct(best[2]['success_rate'])} against {pct(mapped[2]['success_rate'])}, "
            + ("within each other's 95 % intervals)." if overlap else "outside its 95 % interval).")
        )
    elif mapped is not None:
        out.append(f"Under them the learned map scores highest ({pct(mapped[2]['success_rate'])}).")
    if mapped is not None and mapped[2].get("hold_share") is not None:
        out.append(
            f"The map holds its action in {100 * mapped[2]['hold_share']:.0f} % of the periods "
            "(no state matched)."
        )
    return " ".join(out) + "\n"


def markdown(report: dict) -> str:
    """The Markdown tables of a ``robustness`` report: its title, the base level, the sweeps."""
    lines = report["lines"]
    out = ["# Robustness: closed-loop success with vision in the loop", "", base_markdown(report)]
    base = report["base_level"]
    if report["sweeps"]:
        out += [
            "## Summary",
            "",
            "| disturbance | strengths | "
            + " | ".join(f"{ln}: base / worst" for ln in lines)
            + " |",
            "|---|---|" + "---:|" * len(lines),
        ]
        for sw in report["sweeps"]:
            cells = []
            for ln in lines:
                worst = min(sw["results"][ln], key=lambda c: c["success_rate"])
                cells.append(
                    f"{100 * base[ln]['success_rate']:.0f} / {100 * worst['success_rate']:.0f} %"
                )
            strengths = ", ".join(f"{s:g}" for s in sw["strengths"])
            out.append(f"| {sw['name']} | {strengths} | " + " | ".join(cells) + " |")
        out.append("")
    for sw in report["sweeps"]:
        out += [
            f"## {sw['name']}: {sw['label']}",
            "",
            "| strength | " + " | ".join(lines) + " |",
            "|---:|" + "---:|" * len(lines),
        ]
        for j, s in enumerate(sw["strengths"]):
            mark = " (base)" if s == sw["base_strength"] else ""
            row = " | ".join(format_rate(sw["results"][ln][j]) for ln in lines)
            out.append(f"| {s:g}{mark} | {row} |")
        out.append("")
    if report.get("appearances"):
        looks = report["appearances"]
        out += [
            "## appearance: the base level under appearance presets",
            "",
            "| appearance | " + " | ".join(lines) + " |",
            "|---|" + "---:|" * len(lines),
            "| studio (base) | " + " | ".join(format_rate(base[ln]) for ln in lines) + " |",
        ]
        for j, name in enumerate(looks["presets"]):
            rates = " | ".join(format_rate(looks["results"][ln][j]) for ln in lines)
            out.append(f"| {name} | {rates} |")
        out.append("")
    return "\n".join(out)


def plot(report: dict, out: Path) -> list[str]:
    """One PNG per disturbance: success rate against strength, one line per method x variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for sw in report["sweeps"]:
        fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=100)
        xs = sw["strengths"]
        for k, ln in enumerate(report["lines"]):
            cells = sw["results"][ln]
            y = [c["success_rate"] for c in cells]
            err = [
                [c["success_rate"] - c["ci95"][0] for c in cells],
                [c["ci95"][1] - c["success_rate"] for c in cells],
            ]
            dx = (k - (len(report["lines"]) - 1) / 2) * 0.008 * (max(xs) - min(xs) or 1)
            ax.errorbar(
                [x + dx for x in xs],
                y,
                yerr=err,
                marker="o",
                capsize=3,
                linestyle="--" if ln.endswith("/kalman") else "-",
                label=ln,
            )
        ax.axvline(sw["base_strength"], color="0.7", linewidth=1, zorder=0)
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(sw["label"])
        ax.set_ylabel("success rate")
        ax.set_title(f"{sw['name']} (vision in the loop)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
        fig.tight_layout()
        path = out / f"{sw['name']}.png"
        write_figure(fig, path)
        plt.close(fig)
        paths.append(str(path))
    return paths


def summary(report: dict, out: Path) -> str:
    """The one line saying where a run wrote, how long it took and the base level's success."""
    base = report["base_level"]
    return (
        f"wrote {Path(out) / 'robustness.md'}, robustness.json and {len(report['plots'])} plots "
        f"in {report['wall_seconds']:.0f} s; base level: "
        + "; ".join(f"{ln} {format_rate(c)}" for ln, c in base.items())
    )
