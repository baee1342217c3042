"""Table 1 as Markdown: the tables ``lfe reproduce`` writes and the docs show.

``table_markdown`` renders a ``table1.json`` (``lfe_tools.experiments.reproduce``) with the paper's
numbers (``PAPER``) beside it (``table_rows_markdown``: the table alone, as the README shows it),
``failures_markdown`` its failure breakdown, and ``markdown_from_json`` the table, the findings
(``lfe_tools.experiments.table1_findings``) and the failure breakdown from a saved file, running
nothing.
"""

from __future__ import annotations

from pathlib import Path

#: The paper's Table 1 (states, search steps, success rate %).
PAPER = {"previous": (243, 500e6, 77.4), "default": (33, 41e6, 83.3)}


def failures_markdown(failures: dict) -> str:
    """The breakdown of ``_failures`` as Markdown: success by start view, distance and angle."""
    lines = []
    for part, title in (
        ("view", "what the robot saw at its start"),
        ("ball_distance", "robot-to-ball distance"),
        ("approach", "angle at the ball between robot and goal (180: behind the ball)"),
    ):
        lines += [f"By {title}:", "", "| placements | bin | " + " | ".join(failures) + " |"]
        lines.append("|---|---|" + "---:|" * len(failures))
        first = next(iter(failures.values()))
        for kind in first:
            for i, cell in enumerate(first[kind][part]):
                vals = []
                for key in failures:
                    c = failures[key][kind][part][i]
                    rate = "-" if c["success_rate"] is None else f"{c['success_rate']:.0%}"
                    vals.append(f"{rate} (n={c['episodes']})")
                lines.append(f"| {kind} | {cell['bin']} | " + " | ".join(vals) + " |")
        lines.append("")
    return "\n".join(lines)


def _stop_text(stop: dict | None) -> str:
    if stop is None:
        return "-"
    text = f"S{stop['levels']}, {stop['stopped_because']}; "
    views = stop.get("view_coverage") or {"both": stop["state_coverage"]}
    geo = "views " + "/".join(f"{v:.0%}" for v in views.values())
    if stop["coverage_measure"] == "states":
        return text + geo
    return text + f"closed loop {stop['coverage']:.0%}, {geo}"


def _shares(r: dict | None) -> str:
    if r is None or r.get("state_share") is None:
        return "-"
    return f"{r['state_share']:.2f} / {r['hold_share']:.2f} / {r['fallback_share']:.2f}"


def _pct(r: dict | None) -> str:
    if r is None or not r["episodes"]:
        return "-"
    lo, hi = r["ci95"]
    return f"{r['success_rate']:.1%} ({lo:.1%}-{hi:.1%}, n={r['episodes']})"


def _steps(n: float) -> str:
    return f"{n / 1e6:.2f} M" if n >= 1e5 else f"{int(n):,}"


def table_rows_markdown(table: dict) -> str:
    """Table 1's markdown table alone (header and one line per row), the paper's numbers beside."""
    lines = [
        "| method | rule | states | search steps | success, vision, visible (95 % CI) | "
        "success, vision, anywhere (95 % CI) | exact, visible / anywhere | "
        "periods state / hold / rule, visible | periods state / hold / rule, anywhere | "
        "wall time | build stopped (coverage) | seeds | vision on `randomized`, visible | "
        "paper: states / search / success |",
        "|---|---|---:|---:|---:|---:|---:|---|---|---:|---|---|---:|---|",
    ]
    for r in table["rows"]:
        paper = PAPER.get(r["method"])
        ref = f"{paper[0]} / {paper[1] / 1e6:.0f} M / {paper[2]:.1f} %" if paper else "-"
        exact = (
            f"{r['exact_visible']['success_rate']:.1%} / {r['exact_anywhere']['success_rate']:.1%}"
            if r.get("exact_visible") and r.get("exact_anywhere")
            else "-"
        )
        lines.append(
            f"| {r['label']} | {'yes' if r.get('uses_rule') else 'no'} | "
            f"{r.get('states_note') or r['n_states']} | "
            f"{_steps(r['search_steps'])} | "
            f"{_pct(r['vision_visible'])} | {_pct(r['vision_anywhere'])} | {exact} | "
            f"{_shares(r['vision_visible'])} | {_shares(r['vision_anywhere'])} | "
            f"{r['wall_seconds']:.0f} s | {_stop_text(r.get('stop'))} | {_seeds_cell(r)} | "
            f"{_pct(r.get('vision_randomized'))} | {ref} |"
        )
    return "\n".join(lines) + "\n"


def _seeds_cell(r: dict) -> str:
    """How many seeds a row was run with: a learned row without ``seeds`` is one."""
    if r.get("seeds"):
        return f"{len(r['seeds'])} (seed 0 shown)"
    learned = not r.get("uses_rule") and r["method"] != "rule"
    return "1" if learned else "-"


def _spread(sp: dict | None) -> str:
    if not sp:
        return "-"
    return f"{sp['mean']:.1%} ({sp['min']:.1%}-{sp['max']:.1%})"


def ledger_markdown(table: dict, method: str = "default") -> str:
    """Where a build's search steps went, level by level (its ``ledger``), and their sum."""
    row = next((r for r in table["rows"] if r["method"] == method), None)
    if not row or not row.get("ledger"):
        return ""
    parts = ("trial_steps", "verify_steps", "coverage_steps", "drive_steps")
    lines = [
        "| level | starts | kept | trials | trial steps | verification | coverage checks | "
        "drives to starts | search steps | coverage, visible / anywhere |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for e in row["ledger"]:
        lines.append(
            f"| {e['level']} | {e['kind']} | {'yes' if e['kept'] else '**no**'} | "
            f"{e['trials']:,} | " + " | ".join(f"{e[k]:,}" for k in parts)
            + f" | {e['search_steps']:,} | {e['coverage']:.0%} / {e['coverage_anywhere']:.0%} |"
        )  # fmt: skip
    total = {k: sum(e[k] for e in row["ledger"]) for k in (*parts, "search_steps", "trials")}
    lines.append(
        f"| all | | | {total['trials']:,} | " + " | ".join(f"{total[k]:,}" for k in parts)
        + f" | **{total['search_steps']:,}** | |"
    )  # fmt: skip
    dropped = sum(e["search_steps"] for e in row["ledger"] if not e["kept"])
    share = dropped / max(total["search_steps"], 1)
    lines += [
        "",
        f"{row['label']}, seed 0: where its {total['search_steps']:,} search steps went "
        "(trials, the closed-loop verification of trials that entered the map, the coverage "
        "checks after each level, the drives to the starts); coverage is the closed-loop "
        "success on the build's own coverage starts after the level. Levels not kept cost "
        f"{dropped:,} steps, {share:.0%} of the build (target at most 10 %: "
        + ("met" if share <= 0.10 else "**missed**") + ").",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


#: Issue 24's targets for the default build: search steps, and the share of levels not kept.
SEARCH_TARGET, NOT_KEPT_TARGET = 500_000, 0.10


def map_search_markdown(doc: dict) -> str:
    """The committed default map's search (its metadata's ledger) against issue 24's targets."""
    meta = doc["metadata"]
    total = int(meta["search_steps"])
    levels = meta["levels"]
    dropped = sum(int(lv["search_steps"]) for lv in levels if not lv["kept"])
    share = dropped / max(total, 1)

    def verdict(ok: bool) -> str:
        return "met" if ok else "missed"

    return (
        f"The committed default map (`datasets/maps/default.json`, {len(doc['states'])} states, "
        f"built with today's defaults) counts {total:,} search steps, everything counted: "
        f"{verdict(total <= SEARCH_TARGET)} against the target of at most "
        f"{SEARCH_TARGET / 1e6:.1f} M. Its {sum(not lv['kept'] for lv in levels)} levels not "
        f"kept cost {dropped:,} of them, {share:.0%} (target at most {NOT_KEPT_TARGET:.0%}: "
        f"{verdict(share <= NOT_KEPT_TARGET)}); where the rest goes is in "
        "[docs/states.md](docs/states.md).\n"
    )


def settings_markdown(table: dict) -> str:
    """One sentence on the peers' network settings: which were tuned, at what cost in steps."""
    peers = [r for r in table["rows"] if r.get("settings")]
    if not peers:
        return ""
    tuned = [r for r in peers if r.get("tuning")]
    parts = [
        f"{r['label']} uses the settings `{r['settings']}`, chosen by `lfe tune-peers` from "
        f"{', '.join(f'`{c}`' for c in r['tuning']['candidates'])} on its validation curve "
        f"({r['tuning']['rule']}); the tuning ran {r['tuning']['cost_steps']:,} steps, beside "
        f"the row's {r['search_steps']:,} search steps"
        for r in tuned
    ]
    rest = [r for r in peers if not r.get("tuning")]
    if rest:
        parts.append(
            "not tuned in this run: "
            + ", ".join(f"{r['label']} (`{r['settings']}`)" for r in rest)
        )
    return "Peers' network settings (docs/peers.md, \"Tuning\"): " + "; ".join(parts) + "."


def seeds_markdown(table: dict) -> str:
    """The seeded rows over their seeds: mean (lowest-highest), and each seed's figures."""
    rows = [r for r in table["rows"] if r.get("seeds")]
    if not rows:
        return ""
    lines = [
        "| method | seeds | states | search steps | vision, visible | vision, anywhere | "
        "exact, visible | exact, anywhere | each seed: vision visible / anywhere |",
        "|---|---:|---|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        sp = r["seed_spread"]
        st, steps = sp["n_states"], sp["search_steps"]
        states = r.get("states_note") or f"{st['mean']:.0f} ({st['min']:.0f}-{st['max']:.0f})"
        each = "; ".join(
            f"{e['seed']}: {e['vision_visible']['success_rate']:.1%} / "
            f"{e['vision_anywhere']['success_rate']:.1%}"
            for e in r["seeds"]
        )
        lines.append(
            f"| {r['label']} | {len(r['seeds'])} | "
            f"{states} | "
            f"{_steps(steps['mean'])} ({_steps(steps['min'])}-{_steps(steps['max'])}) | "
            f"{_spread(sp.get('vision_visible'))} | {_spread(sp.get('vision_anywhere'))} | "
            f"{_spread(sp.get('exact_visible'))} | {_spread(sp.get('exact_anywhere'))} | {each} |"
        )  # fmt: skip
    lines += [
        "",
        "Mean over the seeds (lowest-highest). Seeds: the builder's for the builds, the "
        "learner's for Q-learning and the peers; every seed on the same held-out placements. "
        "The strongest peer is the peer row with the highest success from `anywhere` "
        "placements (vision) at seed 0.",
    ]
    return "\n".join(lines) + "\n"


def headline_markdown(table: dict) -> str:
    """The README's headline table, six columns: Table 1's main figures and the paper's.

    Method, states, search steps, success with vision in the loop from ``visible`` and from
    ``anywhere`` placements, the paper's states / search / success. Rows that let a
    hand-written rule act say so in their method cell; the full table (every column) is
    ``table_rows_markdown``.
    """
    lines = [
        "| method | states | search steps | success from `visible` | success from `anywhere` | "
        "paper: states / search / success |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in table["rows"]:
        paper = PAPER.get(r["method"])
        ref = f"{paper[0]} / {paper[1] / 1e6:.0f} M / {paper[2]:.1f} %" if paper else "-"
        rule = " (a rule of ours acts)" if r.get("uses_rule") else ""
        lines.append(
            f"| {r['label']}{rule} | {r.get('states_note') or r['n_states']} | "
            f"{_steps(r['search_steps'])} | {r['vision_visible']['success_rate']:.1%} | "
            f"{r['vision_anywhere']['success_rate']:.1%} | {ref} |"
        )
    return "\n".join(lines) + "\n"


def table_markdown(table: dict) -> str:
    """Table 1 as a markdown table with the paper's numbers beside it, its legend, reach."""
    from lfe_tools.experiments.report_set import reach_markdown as report_reach_markdown
    from lfe_vision.curves import reach_markdown

    lines = [table_rows_markdown(table).rstrip("\n")]
    s = table["scale"]
    lines += [
        "",
        f"Scale `{s['name']}`: held-out placements seed {table['held_out_seed']}, "
        f"episode limit {table['episode_limit']} periods. Search steps are control periods "
        "(33 ms) of every robot motion while learning: the builder's trials, verification and "
        "closed-loop coverage checks; Q-learning's training and validation episodes up to its "
        "plateau. Rule = yes: a hand-written rule acts where the map has no state (ablation). "
        "Periods: shares of control periods whose action a state, a map-derived hold or a "
        "rule chose. Views: geometric coverage both / ball / goal / none. The kd variant "
        "partitions the paper-mode build's trials (same search steps, wall time includes "
        "that build). PPO and DQN: networks, no discrete states; their search steps are "
        "Q-learning's measure (training and validation up to the plateau).",
    ]
    peers = table.get("peers")
    if peers and peers != "included":
        lines += ["", f"The peers: {peers}"]
    settings = settings_markdown(table)
    if settings:
        lines += ["", settings]
    seeds = seeds_markdown(table)
    if seeds:
        lines += ["", seeds.rstrip("\n")]
    if table.get("seeds_note"):
        lines += ["", f"Seeds: {table['seeds_note']}."]
    ledger = ledger_markdown(table)
    if ledger:
        lines += ["", ledger.rstrip("\n")]
    reach = report_reach_markdown(table) or reach_markdown(table)
    if reach:
        lines += ["", reach.rstrip("\n")]
    return "\n".join(lines) + "\n"


def markdown_from_json(path: Path) -> str:
    """Table 1 and the failure breakdown as Markdown, from a ``table1.json`` (no run)."""
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json

    table = read_json(path, what="table1.json", error=ConfigError)
    md = table_markdown(table)
    from lfe_tools.experiments.table1_findings import findings_markdown

    findings = findings_markdown(table)
    if findings:
        md += "\n" + findings
    if table.get("failures"):
        md += "\n" + failures_markdown(table["failures"])
    return md


def curves_from_json(path: Path, png: Path) -> Path:
    """Draw the learning curves of a saved ``table1.json`` into ``png``; returns its path."""
    from lfe_vision.curves import plot_learning_curves
    from lfe_vision.errors import ConfigError
    from lfe_vision.jsonfile import read_json

    table = read_json(path, what="table1.json", error=ConfigError)
    return plot_learning_curves(table, png)
