"""MJCF fragments of an appearance preset: textures, lights, stripes, distractors, clutter.

``scene_parts(config, preset)`` returns the strings ``sim_render.scene.scene_xml`` puts into its
template. For ``studio`` every part is exactly the text the template had before presets existed,
so the studio scene compiles to the same model and renders the same bytes.
"""

from __future__ import annotations

import numpy as np

from sim_render.config import SceneConfig
from sim_render.presets import DISTRACTOR_PREFIX, AppearancePreset

#: Seed of the fixed layout of background clutter (the same in every episode and process).
CLUTTER_SEED = 25
#: Floor materials compiled into every preset with a texture; ``AppearanceRig`` switches among them.
FLOOR_VARIANTS = ("floor_none", "floor_grass", "floor_carpet")
SHADOW_MAP_SIZE = 1024


def _rgba(rgb: tuple[float, float, float]) -> str:
    return f"{rgb[0]:.4f} {rgb[1]:.4f} {rgb[2]:.4f} 1"


def _vec(v: tuple[float, ...]) -> str:
    return " ".join(f"{x:.4f}" for x in v)


def _assets(config: SceneConfig, look: AppearancePreset) -> str:
    """Textures and the floor variants (materials no geom uses until the rig switches to one)."""
    g = config.floor_rgb
    dark = tuple(0.75 * c for c in g)
    grey = (0.30, 0.31, 0.34)
    return (
        f'\n    <texture name="tex_grass" type="2d" builtin="flat" width="128" height="128" '
        f'rgb1="{_vec(g)}" mark="random" random="0.35" markrgb="{_vec(dark)}"/>'
        f'\n    <texture name="tex_carpet" type="2d" builtin="checker" width="64" height="64" '
        f'rgb1="{_vec(grey)}" rgb2="{_vec(tuple(0.85 * c for c in grey))}" mark="random" '
        f'random="0.2" markrgb="0.22 0.23 0.26"/>'
        f'\n    <material name="floor_none" rgba="{_rgba(g)}" specular="0" shininess="0"/>'
        f'\n    <material name="floor_grass" texture="tex_grass" texrepeat="4 4" texuniform="true" '
        f'rgba="1 1 1 1" specular="0" shininess="0"/>'
        f'\n    <material name="floor_carpet" texture="tex_carpet" texrepeat="20 20" '
        f'texuniform="true" '
        f'rgba="1 1 1 1" specular="0" shininess="0"/>'
        f'\n    <material name="stripe" texture="tex_grass" texrepeat="4 4" texuniform="true" '
        f'rgba="0.82 0.86 0.82 1" specular="0" shininess="0"/>'
    )


def _floor_material(config: SceneConfig, look: AppearancePreset) -> str:
    if look.floor_texture == "none":
        return (
            f'<material name="floor" rgba="{_rgba(config.floor_rgb)}" specular="0" shininess="0"/>'
        )
    tex, rep = {"grass": ("tex_grass", "4 4"), "carpet": ("tex_carpet", "20 20")}[
        look.floor_texture
    ]
    return (
        f'<material name="floor" texture="{tex}" texrepeat="{rep}" texuniform="true" '
        f'rgba="1 1 1 1" specular="0" shininess="0"/>'
    )


def _lights(config: SceneConfig, look: AppearancePreset) -> str:
    if not look.lights:
        li = config.light_intensity
        return (
            f'<light name="sun" directional="true" pos="0 0 5" dir="0.3 0.2 -1"\n'
            f'           diffuse="{li:.3f} {li:.3f} {li:.3f}" specular="0 0 0" castshadow="false"/>'
        )
    return "\n    ".join(
        f'<light name="{"sun" if i == 0 else f"light_{i}"}" '
        f'directional="{str(s.directional).lower()}" '
        f'pos="{_vec(s.pos)}" dir="{_vec(s.dir)}" diffuse="{_vec(s.diffuse)}" '
        f'specular="{_vec(s.specular)}" castshadow="{str(s.castshadow).lower()}"/>'
        for i, s in enumerate(look.lights)
    )


def _stripes(config: SceneConfig, n: int) -> list[str]:
    """Every other one of ``n`` stripes across the field, just above the floor, under the lines."""
    fl, fw = 0.5 * config.field_length, 0.5 * config.field_width
    w = config.field_length / n
    return [
        f'<geom name="stripe_{i}" type="box" pos="{-fl + (i + 0.5) * w:.4f} 0 0.0002" '
        f'size="{0.5 * w:.4f} {fw:.4f} 0.0002" material="stripe" contype="0" conaffinity="0"/>'
        for i in range(1, n, 2)
    ]


def _distractors(look: AppearancePreset) -> list[str]:
    """Distractors start far away under the floor; the rig places them each episode."""
    out = []
    for d in look.distractors:
        size = _vec(d.size if d.shape == "box" else d.size[:2])
        out.append(
            f'<geom name="{DISTRACTOR_PREFIX}{d.name}" type="{d.shape}" pos="0 0 -10" '
            f'size="{size}" '
            f'rgba="{_rgba(d.rgb)}" contype="0" conaffinity="0"/>'
        )
    return out


def _clutter(config: SceneConfig, n: int) -> list[str]:
    """Stands, panels and people-sized capsules behind the field lines, in a fixed seeded layout."""
    rng = np.random.default_rng(CLUTTER_SEED)
    fl, fw = 0.5 * config.field_length, 0.5 * config.field_width
    out = []
    for i in range(n):
        side = i % 4
        depth = rng.uniform(1.6, 3.6)
        along = rng.uniform(-1.0, 1.0)
        if side == 0:
            x, y = fl + depth, along * (fw + 2.0)
        elif side == 1:
            x, y = along * (fl + 2.0), fw + depth
        elif side == 2:
            x, y = along * (fl + 2.0), -fw - depth
        else:
            x, y = -fl - depth, along * (fw + 2.0)
        shade = rng.uniform(0.25, 0.7)
        rgb = (shade, shade * rng.uniform(0.85, 1.05), shade * rng.uniform(0.75, 1.0))
        if i % 3 == 2:  # a person
            r, h = 0.18, rng.uniform(0.55, 0.7)
            out.append(
                f'<geom name="clutter_{i}" type="capsule" pos="{x:.3f} {y:.3f} {h + r:.3f}" '
                f'size="{r:.3f} {h:.3f}" rgba="{_rgba(rgb)}" contype="0" conaffinity="0"/>'
            )
        else:  # a stand or panel
            sx, sy, sz = rng.uniform(0.2, 0.9), rng.uniform(0.2, 0.9), rng.uniform(0.2, 1.1)
            out.append(
                f'<geom name="clutter_{i}" type="box" pos="{x:.3f} {y:.3f} {sz:.3f}" '
                f'size="{sx:.3f} {sy:.3f} {sz:.3f}" rgba="{_rgba(rgb)}" '
                f'contype="0" conaffinity="0"/>'
            )
    return out


def scene_parts(config: SceneConfig, look: AppearancePreset) -> dict[str, str]:
    """The template's preset-dependent strings (studio: the template's original text)."""
    studio = look.is_studio
    ambient = config.ambient if look.ambient is None else look.ambient
    spec = 0.1 if look.material_specular is None else look.material_specular
    geoms = [] if studio else _stripes(config, look.stripes) if look.stripes else []
    if not studio:
        geoms += _distractors(look) + _clutter(config, look.clutter)
    return {
        "shadowsize": str(SHADOW_MAP_SIZE if look.shadows else 0),
        "ambient": f"{ambient:.3f}",
        "floor_material": _floor_material(config, look),
        "extra_assets": "" if studio else _assets(config, look),
        "specular": f"{spec:g}",
        "lights": _lights(config, look),
        "wall_rgba": f"{look.wall_rgb[0]:g} {look.wall_rgb[1]:g} {look.wall_rgb[2]:g} 1",
        "extra_geoms": "".join("\n    " + g for g in geoms),
    }


__all__ = ["CLUTTER_SEED", "FLOOR_VARIANTS", "SHADOW_MAP_SIZE", "scene_parts"]
