"""One small PNG per appearance preset for docs/simulator.md.

Run: ``python -m lfe_tools.experiments.gallery docs/images``.

Each image is the onboard camera's first ``visible`` frame of ``render_frameset`` (seed 1) in that
preset, halved to 256x240 so the committed files stay small.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

from sim_render.frameset import render_frameset
from sim_render.presets import PRESET_NAMES


def write_gallery(folder: Path, seed: int = 1) -> list[Path]:
    """Write ``appearance_<preset>.png`` for every preset into ``folder``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in PRESET_NAMES:
        fs = render_frameset(1, seed=seed, preset=name, mix={"visible": 1.0}, segmentation=False)
        small = cv2.resize(fs.frames[0], (256, 240), interpolation=cv2.INTER_AREA)
        path = folder / f"appearance_{name}.png"
        cv2.imwrite(str(path), small[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
        out.append(path)
    return out


if __name__ == "__main__":
    for p in write_gallery(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/images")):
        print(p, p.stat().st_size)
