"""The reference `illum sweep` would render, planned so that it can be
rendered in parts instead: the same spp, depth, seed and sampler
(`src/sweep.rs`, `src/sweep/reference.rs` in the repository):

- global mode, `--reference-spp` samples (default 1024);
- max_depth: `--reference-depth` if given; else the deepest of the sweep's
  `--max-depth` values (−1, no limit, if any is −1); else the scene's;
- seed: the sweep's seed (its `--seed`, else the scene's) XOR 0x5EED0F7EF00D
  (`sweep::reference_seed`: its noise independent of the renders');
- the independent sampler, Phong shading (the sweep renders both modes alike).

The scene's own max_depth, seed and size come from `illum info SCENE`, so the
defaults are illum's own.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from typing import List, Optional, Sequence

REFERENCE_SEED_XOR = 0x5EED_0F7E_F00D


class PlanError(Exception):
    """The scene cannot be read (illum's message) or its info not parsed."""


@dataclass(frozen=True)
class SceneRender:
    """The scene's [render] values that the plan needs."""

    width: int
    height: int
    max_depth: int
    seed: int


def scene_render(illum: str, scene: str) -> SceneRender:
    """The scene's size, max_depth and seed, as `illum info` prints them."""
    proc = subprocess.run(
        [illum, "info", scene], stdin=subprocess.DEVNULL, capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise PlanError(proc.stderr.strip())
    line = next((l for l in proc.stdout.splitlines() if l.startswith("render")), "")
    m = re.search(r"(\d+)×(\d+), \d+ spp, max_depth (-?\d+), .* seed (\d+)", line)
    if m is None:
        raise PlanError(f"cannot read the scene's render settings from `illum info`: {line!r}")
    return SceneRender(int(m[1]), int(m[2]), int(m[3]), int(m[4]))


def reference_depth(explicit: Optional[int], curve_depths: Sequence[int], scene_depth: int) -> int:
    """`sweep::reference_depth`: explicit, else the deepest curve (−1 the
    deepest), else the scene's."""
    if explicit is not None:
        return explicit
    if curve_depths:
        return -1 if any(d < 0 for d in curve_depths) else max(curve_depths)
    return scene_depth


def reference_seed(seed: int) -> int:
    """`sweep::reference_seed`."""
    return seed ^ REFERENCE_SEED_XOR


def reference_flags(
    scene: SceneRender,
    spp: int,
    depth: int,
    seed: Optional[int],
    width: Optional[int],
    height: Optional[int],
    keep_coefficients: bool,
) -> List[str]:
    """The `illum render` flags of every part of the sweep's reference."""
    flags = [
        "--mode", "global",
        "--spp", str(spp),
        "--max-depth", str(depth),
        "--seed", str(reference_seed(scene.seed if seed is None else seed)),
        "--sampler", "independent",
        "--shading", "phong",
        "--width", str(scene.width if width is None else width),
        "--height", str(scene.height if height is None else height),
    ]
    if keep_coefficients:
        flags.append("--keep-coefficients")
    return flags
