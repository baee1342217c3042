"""``lfe reproduce`` at the tiny scale (every row, resumable) and the Figure 5 plots."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from lfe_tools.experiments.reproduce import LABELS, METHODS, PEER_METHODS, SCALES, reproduce
from lfe_vision.actions import Action
from lfe_vision.errors import ConfigError
from lfe_vision.figures import ACTION_COLOURS, SliceGrid, division, log_figure5, write_figure5
from lfe_vision.policies import load_policy_dict
from lfe_vision.states.ellipsoid import ConcentrationEllipsoid
from lfe_vision.states.statemap import State, StateMap
from lfe_vision.states.transform import transform

#: End to end (about 20 s of build and rendering): make test-fast leaves it out.
pytestmark = pytest.mark.slow

#: The rows every install runs (the peers' rows need the [peers] extra: tests/test_peers.py).
CORE = tuple(k for k in METHODS if k not in PEER_METHODS)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    lines: list[str] = []
    table = reproduce(out, scale="tiny", peers=False, say=lines.append)
    return out, table, lines


def test_table_has_every_row(tiny_run):
    out, table, lines = tiny_run
    on_disk = json.loads((out / "table1.json").read_text())
    assert [r["method"] for r in on_disk["rows"]] == list(CORE)
    tiny = SCALES["tiny"]
    rows = {r["method"]: r for r in on_disk["rows"]}
    for r in on_disk["rows"]:
        if r["method"] == "rule":  # the ablation: no states, no search, the rule drives
            assert r["n_states"] == 0 and r["search_steps"] == 0
            assert len(StateMap.load(r["policy"])) == 0
        else:
            assert r["search_steps"] > 0 and r["wall_seconds"] > 0
        assert r["vision_visible"]["episodes"] == tiny.episodes
        assert r["vision_anywhere"]["episodes"] == tiny.episodes_anywhere
        assert (
            r["exact_visible"]["episodes"] == r["exact_anywhere"]["episodes"] == tiny.fast_episodes
        )
        for k in ("vision_visible", "vision_anywhere", "exact_visible", "exact_anywhere"):
            lo, hi = r[k]["ci95"]
            assert 0.0 <= lo <= r[k]["success_rate"] <= hi <= 1.0
            shares = [r[k][s] for s in ("state_share", "hold_share", "fallback_share")]
            assert sum(shares) == pytest.approx(1.0)
        # Only the two labelled ablations use a rule, and only they ever let one act.
        assert r["uses_rule"] == (r["method"] in ("rule", "default_rule"))
        if not r["uses_rule"]:
            assert r["vision_visible"]["fallback_share"] == 0.0
            assert r["exact_anywhere"]["fallback_share"] == 0.0
    assert rows["rule"]["exact_anywhere"]["fallback_share"] > 0.5
    assert rows["rule"]["exact_anywhere"]["state_share"] == 0.0
    assert rows["previous"]["n_states"] == 319
    assert rows["default_rule"]["policy"] == rows["default"]["policy"]
    # Builder rows say how their build ended: the paper's stop for paper/split/gaussian,
    # closed-loop coverage for the default and lean builds; the others have no build.
    for key in ("paper", "split", "gaussian", "default", "lean"):
        stop = rows[key]["stop"]
        assert stop["coverage_measure"] == (
            "closed_loop" if key in ("default", "lean") else "states"
        )
        assert stop["stopped_because"] in (
            "coverage reached",
            "a level added nothing",
            "max_levels",
        )
        assert 1 <= stop["levels"] <= tiny.max_levels
        assert set(stop["view_coverage"]) == {"both", "ball", "goal", "none"}
        assert len(rows[key]["states"]) == rows[key]["n_states"]
    assert all(rows[k]["stop"] is None for k in ("previous", "kd", "rule"))
    # kd partitions the paper-mode build's trials: same search steps.
    assert rows["kd"]["search_steps"] == rows["paper"]["search_steps"]
    assert on_disk["paper"][0] == {
        "method": "previous",
        "n_states": 243,
        "search_steps": 500e6,
        "success_rate": 0.774,
    }
    md = (out / "table1.md").read_text().splitlines()
    first = md[: md.index("")]  # Table 1 itself (the seeds and reach tables follow)
    body = [ln for ln in first if ln.startswith("| ") and not ln.startswith("| method")]
    assert len(body) == len(CORE)
    assert all(ln.count("|") == md[0].count("|") for ln in body)
    for key, ln in zip(CORE, body, strict=True):
        rule = "yes" if key in ("rule", "default_rule") else "no"
        assert ln.startswith(f"| {LABELS[key]} | {rule} | {rows[key]['n_states']} |")
    assert "33 / 41 M / 83.3 %" in body[0] and "243 / 500 M / 77.4 %" in body[1]
    assert any(ln.startswith(f"[{len(CORE)}/{len(CORE)}]") for ln in lines)  # progress lines
    # Where the headline map and the rule fail, generated from the same run.
    fails = on_disk["failures"]
    for key in ("default", "rule"):
        for kind in ("visible", "anywhere"):
            part = fails[key][kind]
            assert (
                sum(c["episodes"] for c in part["view"]) == part["episodes"] == tiny.fast_episodes
            )
            assert sum(c["episodes"] for c in part["approach"]) == part["episodes"]
    assert (out / "failures.md").read_text().startswith("By what the robot saw")


def test_policies_load_through_the_common_entry_point(tiny_run):
    from lfe_vision.policies import controller_from_dict, load_policy_dict

    _, table, _ = tiny_run
    formats = set()
    for r in table["rows"]:
        d = load_policy_dict(r["policy"])
        formats.add(d["format"])
        assert hasattr(controller_from_dict(d, None), "act")
    assert formats == {"lfe-q-table", "lfe-state-map", "lfe-kd-states"}
    rows = {r["method"]: r for r in table["rows"]}
    smap = StateMap.load(rows["gaussian"]["policy"])
    assert smap.metadata["builder"]["boundary"] == "gaussian"


def test_run_is_resumable(tiny_run):
    out, table, _ = tiny_run
    (out / "rows" / "gaussian.vision.json").unlink()  # as if interrupted there
    lines: list[str] = []
    again = reproduce(out, scale="tiny", peers=False, say=lines.append)
    cached = [ln for ln in lines if "cached" in ln]
    # Per method: build, vision, exact-feature steps; per learned row its report set; per
    # further seed (2 of the headline, 2 of Q-learning) the same four; the headline on the
    # randomized look and the failure breakdown; all cached but the deleted one.
    learned = len(CORE) - 2  # all but the two rule ablations
    assert len(cached) == 3 * len(CORE) + learned + 2 * 2 * 4 + 1 + 1 - 1
    assert not any("gaussian.vision: cached" in ln for ln in lines)
    assert again["rows"] == table["rows"]  # the same numbers: recomputed episodes are seeded
    with pytest.raises(ConfigError, match="another scale"):
        reproduce(out, scale="small", say=lines.append)


def test_a_row_whose_policy_was_replaced_is_measured_again(tiny_run):
    """A policy file changed after its row was measured: that row's steps run again."""
    out, table, _ = tiny_run
    rule = out / "policies" / "rule.json"
    original = rule.read_bytes()
    rule.write_text(json.dumps({**json.loads(original), "note": "replaced"}))
    lines: list[str] = []
    again = reproduce(out, scale="tiny", peers=False, say=lines.append)
    assert f"  rule: {rule} changed since the row was measured: measuring it again" in lines
    assert not any(ln.startswith("  rule.") and "cached" in ln for ln in lines)
    assert any("gaussian.build: cached" in ln for ln in lines)  # the other rows stay cached
    assert rule.read_bytes() == original  # made again, as the first run made it
    assert again["rows"] == table["rows"]


def test_an_interrupted_build_resumes_inside_the_build(tiny_run, tmp_path):
    """Ctrl-C during a build's second level: the next run goes on from its level-1 checkpoint."""
    _, table, _ = tiny_run
    out = tmp_path / "run"

    def interrupt_at_level_2(line: str) -> None:
        if "level 2: " in line and "trials from" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reproduce(out, scale="tiny", peers=False, say=interrupt_at_level_2)
    partial = sorted(p.name for p in (out / "policies").glob("*.partial.json"))
    assert len(partial) == 1  # the build in progress left its checkpoint after level 1
    key = partial[0].split(".")[0]
    # Every other row is the uninterrupted run's (cached): only the interrupted build is redone.
    for f in (tiny_run[0] / "rows").iterdir():
        if f.name.split(".")[0] != key:
            shutil.copy2(f, out / "rows" / f.name)
    lines: list[str] = []
    again = reproduce(out, scale="tiny", peers=False, say=lines.append)
    assert any(f"resumed from {out / 'policies' / partial[0]} after level 1" in ln for ln in lines)
    assert any(": cached (" in ln for ln in lines)  # the other rows came from the copy
    assert not list((out / "policies").glob("*.partial.*"))  # removed once the build is whole
    # The resumed build is the uninterrupted one: same map, same search, same success.
    ours = {r["method"]: r for r in again["rows"]}[key]
    theirs = {r["method"]: r for r in table["rows"]}[key]
    for field in ("n_states", "search_steps", "vision_visible", "exact_anywhere"):
        assert ours[field] == theirs[field], field


def test_figure5_written_by_reproduce(tiny_run):
    out, table, _ = tiny_run
    images = [cv2.imread(str(out / f"figure5_level{lv}.png")) for lv in (1, 2)]
    for img in images:
        assert img is not None and len(np.unique(img.reshape(-1, 3), axis=0)) > 10  # drawn
    assert (out / "figure5.rrd").stat().st_size > 0
    assert [p["level"] for p in table["figure5"]["panels"]] == [1, 2]


# -- Figure 5 on a map with known content -------------------------------------------------------
def _known_map() -> StateMap:
    """Level 1: FF around a near ball in front; level 2: BB around a far ball to the right."""
    rng = np.random.default_rng(0)

    def state(ball_size, ball_pos, goal_size, action, level):
        x = np.column_stack(
            [
                ball_size * np.exp(0.15 * rng.normal(size=500)),
                ball_pos + 15 * rng.normal(size=500),
                goal_size * np.exp(0.15 * rng.normal(size=500)),
                5 * rng.normal(size=500),
                0.02 * rng.normal(size=500),
            ]
        )
        e = ConcentrationEllipsoid(reg=0.0).fit(transform(x))
        return State(e.mean_, e.covariance_, int(action), level, 7.0)

    return StateMap([state(150, 0, 80, Action.FF, 1), state(30, 100, 30, Action.BB, 2)])


def _colour_pixels(img_bgr: np.ndarray, action: Action, tol: int = 40) -> int:
    rgb = np.array(ACTION_COLOURS[int(action)])
    d = np.abs(img_bgr[..., ::-1].astype(int) - rgb).sum(axis=2)
    return int((d < tol).sum())


def test_figure5_pngs_show_the_states_of_each_level(tmp_path):
    smap = _known_map()
    grid = SliceGrid(n=30)
    summary = write_figure5(smap, tmp_path, grid=grid)
    a = cv2.imread(str(tmp_path / "figure5_level1.png"))
    b = cv2.imread(str(tmp_path / "figure5_level2.png"))
    assert a is not None and b is not None
    assert _colour_pixels(a, Action.FF) > 100 and _colour_pixels(a, Action.BB) == 0
    assert _colour_pixels(b, Action.FF) > 100 and _colour_pixels(b, Action.BB) > 20
    # The counts equal an independent membership test of the grid vectors.
    z = transform(grid.vectors())
    ff = smap.states[0].ellipsoid.contains(z)
    bb = smap.states[1].ellipsoid.contains(z)
    p1, p2 = summary["panels"]
    assert p1["actions"] == {"FF": int(ff.sum())}
    assert not (ff & bb).any() and bb.sum() > 0
    assert p2["actions"] == {"FF": int(ff.sum()), "BB": int(bb.sum())}
    assert json.loads((tmp_path / "figure5.json").read_text()) == summary
    x, act = division(smap, 2, grid)
    assert x.shape == (30**3, 5) and (x[:, 3:] == 0).all()
    assert set(np.unique(act)) <= {-1, int(Action.FF), int(Action.BB)}


def test_figure5_rerun_recording(tmp_path):
    from rerun.chunk import RrdReader

    path = log_figure5(_known_map(), tmp_path / "f5.rrd")
    counts = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path.startswith("/figure5/"):
            batch = chunk.to_record_batch()
            assert "Ellipsoids3D:half_sizes" in batch.schema.names
            counts[chunk.entity_path] = len(batch.column("Ellipsoids3D:centers")[0])
    assert counts == {"/figure5/level_1": 1, "/figure5/level_2": 2}


def test_learning_curves_of_every_learned_row(tiny_run):
    out, table, _ = tiny_run
    rows = {r["method"]: r for r in table["rows"]}
    for key in ("default", "lean"):  # the closed-loop stop: success measured every level
        curve = rows[key]["curve"]
        assert [p["level"] for p in curve] == list(range(1, rows[key]["stop"]["levels"] + 1))
        steps = [p["search_steps"] for p in curve]
        assert steps == sorted(steps) and steps[-1] == rows[key]["search_steps"]
    for key in ("paper", "split", "gaussian"):  # the geometric stop: one point, the build's end
        (point,) = rows[key]["curve"]
        assert point["final"] and point["search_steps"] == rows[key]["search_steps"]
        assert point["success"] == rows[key]["exact_visible"]["success_rate"]
    q = rows["previous"]["curve"]
    assert len(q) >= 1 and all(p["search_steps"] > p["training_steps"] for p in q)
    assert all(rows[k]["curve"] is None for k in ("rule", "default_rule", "kd"))
    img = cv2.imread(str(out / "learning_curves.png"))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 500
    # Every other curve is compared with the headline's final success.
    assert set(table["reach"]) == {"previous", "paper", "split", "gaussian", "lean"}


def test_seeded_rows_report_set_and_randomized_column(tiny_run):
    """The headline and Q-learning over three seeds on the same placements; every learned row's
    snapshots on the report set; the headline map with vision on the randomized look."""
    from lfe_tools.experiments.report_set import REACH_TARGETS
    from lfe_tools.rollouts.protocol import REPORT_EPISODES

    out, table, _ = tiny_run
    tiny = SCALES["tiny"]
    rows = {r["method"]: r for r in table["rows"]}
    for key in ("default", "previous"):
        seeds = rows[key]["seeds"]
        assert [e["seed"] for e in seeds] == [0, 1, 2]
        assert all(e["vision_visible"]["episodes"] == tiny.episodes for e in seeds)
        assert len({Path(e["policy"]).read_bytes() for e in seeds}) == 3  # three learned policies
        sp = rows[key]["seed_spread"]["search_steps"]
        assert sp["min"] <= rows[key]["search_steps"] <= sp["max"]
    assert load_policy_dict(rows["default"]["seeds"][1]["policy"])["metadata"]["builder"][
        "seed"] == 1  # fmt: skip
    assert not any(rows[k].get("seeds") for k in rows if k not in ("default", "previous"))
    # Report-set curves: one point per builder level / validation point, never for the rules.
    for key in ("default", "lean", "previous"):
        curve, own = rows[key]["report_curve"], rows[key]["curve"]
        assert [p["search_steps"] for p in curve] == [p["search_steps"] for p in own]
        assert all(p["episodes"] == REPORT_EPISODES for p in curve)
    assert all(rows[k]["report_curve"] is None for k in ("rule", "default_rule"))
    assert rows["default"]["vision_randomized"]["episodes"] == tiny.episodes
    assert "vision_randomized" not in rows["previous"]
    md = table["markdown"]
    assert "| method | seeds | states | search steps |" in md
    assert " | ".join(f"{k} {t:.0%}" for k, ts in REACH_TARGETS.items() for t in ts) in md
    # The builder rows' ledgers: their levels' steps are the row's search steps.
    for key in ("default", "lean", "paper"):
        ledger = rows[key]["ledger"]
        assert [e["level"] for e in ledger] == list(range(1, rows[key]["stop"]["levels"] + 1))
        assert sum(e["search_steps"] for e in ledger) == rows[key]["search_steps"]
    assert "| level | starts | kept |" in md
    # The failure breakdown has the committed memory map beside the headline.
    assert list(table["failures"]) == ["default", "memory map", "rule"]


def test_missing_peers_extra_is_one_line_not_an_error(tiny_run, monkeypatch):
    """Without Stable-Baselines3 the other rows run and one line says how to add the peers."""
    import sys

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import now fails
    out, table, _ = tiny_run
    lines: list[str] = []
    again = reproduce(out, scale="tiny", say=lines.append)  # peers=None: when installed
    assert [r["method"] for r in again["rows"]] == list(CORE)
    notes = [ln for ln in lines if "peers' rows left out" in ln]
    assert len(notes) == 1 and "pip install -e '.[peers]'" in notes[0]
    assert "make peers" in (out / "table1.md").read_text()
    with pytest.raises(ConfigError, match="Stable-Baselines3 is not installed"):
        reproduce(out, scale="tiny", peers=True, say=lines.append)
