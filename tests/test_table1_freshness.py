"""Table 1's cached rows are measured again when the policy they name was replaced."""

import json

import pytest

from lfe_tools.experiments.table1_freshness import DIGEST, drop_stale_rows, with_policy_digest
from lfe_vision.checkpoint import RunCache
from lfe_vision.dataset.format import sha256_file
from lfe_vision.errors import ConfigError


def _row(cache: RunCache, name: str, policy, *, digest: bool = True) -> None:
    """A cached row as ``lfe reproduce`` leaves it: build, vision and exact-feature steps."""
    build = {"policy": str(policy), "n_states": 1}
    cache.get(f"{name}.build", lambda: with_policy_digest(build) if digest else build)
    cache.get(f"{name}.vision", lambda: {"visible": 1})
    cache.get(f"{name}.fast", lambda: {"visible": 1})


def test_a_replaced_policy_drops_its_row_and_the_rows_derived_from_it(tmp_path):
    cache = RunCache(tmp_path / "run", None, lambda s: None)
    policies = {k: tmp_path / f"{k}.json" for k in ("paper", "kd", "default", "dqn")}
    for k, p in policies.items():
        p.write_text(json.dumps({"policy": k}))
    for k, p in policies.items():
        _row(cache, k, p, digest=k != "dqn")  # dqn: cached before digests were recorded
    _row(cache, "default_seed1", policies["default"])
    cache.get("failures", lambda: {"default": 1})
    lines: list[str] = []
    policies["paper"].write_text(json.dumps({"policy": "paper, trained again"}))

    stale = drop_stale_rows(cache, {"kd": "paper"}, lines.append)

    assert stale == ["paper", "kd"]  # kd's own file is unchanged; it partitions paper's trials
    left = sorted(p.name for p in cache.folder.iterdir())
    expected = [f"{k}.{s}.json" for k in ("default", "default_seed1", "dqn") for s in
                ("build", "fast", "vision")] + ["failures.json"]  # fmt: skip
    assert left == sorted(expected)
    assert lines == [f"  paper: {policies['paper']} changed since the row was measured: "
                     "measuring it again"]  # fmt: skip
    # The row cached without a digest gets its policy's, so a later change is noticed.
    dqn = json.loads(cache.path("dqn.build").read_text())
    assert dqn[DIGEST] == sha256_file(policies["dqn"])
    policies["default"].write_text("{}")
    assert drop_stale_rows(cache, {}, lines.append) == ["default", "default_seed1"]
    assert not cache.path("failures").exists()  # it reads the default row's map
    assert drop_stale_rows(cache, {}, lines.append) == []  # what is left is current


def test_a_row_whose_policy_is_gone_is_an_error_that_deletes_nothing(tmp_path):
    cache = RunCache(tmp_path / "run", None, lambda s: None)
    policy = tmp_path / "gone.json"
    policy.write_text("{}")
    _row(cache, "ppo", policy)
    policy.unlink()
    with pytest.raises(ConfigError, match=r"names the policy .*gone\.json, which is not there"):
        drop_stale_rows(cache, {}, lambda s: None)
    assert len(list(cache.folder.iterdir())) == 3
