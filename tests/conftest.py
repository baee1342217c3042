"""Shared fixtures: one default scene per session (compiling and GL set-up are not free)."""

from __future__ import annotations

import pytest

from sim_render import SceneConfig, SoccerSim


@pytest.fixture(scope="session")
def config() -> SceneConfig:
    return SceneConfig()


@pytest.fixture(scope="session")
def sim(config: SceneConfig) -> SoccerSim:
    return SoccerSim(config)


@pytest.fixture(scope="session")
def renderer(sim: SoccerSim):
    from sim_render.render import Renderer

    r = Renderer(sim.model, sim.config)
    yield r
    r.close()
