"""Every engine kernel compiles for a CUDA GPU, on a machine without one: Warp's code generator
writes the CUDA source and NVRTC compiles it to PTX for sm_90 (an H100), so a kernel that only the
CPU build accepts (a struct, an atomic or a loop the CUDA path lowers differently) fails here, not on
the first GPU it meets. Running on a GPU is tests/test_cuda.py's (skipped without one)."""

from __future__ import annotations

import importlib

import pytest
import warp as wp
from helpers import soft_scene, sphere

from warpdem import effects
from warpdem.engine.broadphase import KERNELS

ARCH = 90
"""sm_90: the H100 / H200 the project's GPU sessions are lent."""

ENGINE_MODULES = (
    "warpdem.engine.contact",
    "warpdem.engine.walls",
    "warpdem.engine.integrate",
    "warpdem.engine.wall_geometry",
    "warpdem.engine.dense_grid",
)
"""The engine modules whose kernels are defined at import (the broad phase's and the effects'
kernels are made by factories, each in its own module)."""


def _compile(module, tmp_path, name: str) -> None:
    try:
        paths = wp.compile_aot_module(module, arch=ARCH, use_ptx=True, module_dir=str(tmp_path / name))
    except RuntimeError as exc:
        if "nvrtc" in str(exc).lower() and "not" in str(exc).lower():
            pytest.skip(f"this Warp build has no NVRTC: {exc}")
        raise
    assert paths and all(p.suffix == ".ptx" and p.stat().st_size > 0 for p in paths), paths


@pytest.mark.parametrize("name", ENGINE_MODULES)
def test_engine_module_compiles_for_cuda(name, tmp_path):
    _compile(importlib.import_module(name), tmp_path, name)


@pytest.mark.parametrize("mode", list(KERNELS))
def test_broadphase_kernels_compile_for_cuda(mode, tmp_path):
    for k, kernel in enumerate(KERNELS[mode]):
        _compile(kernel.module, tmp_path, f"{mode}{k}")


def test_kernels_composed_with_every_effect_compile_for_cuda(tmp_path):
    """The pair, wall and integrate kernels composed with every contact effect of the catalogue
    and the body effect (air drag): the code the effects' wp.funcs add is compiled too."""
    from warpdem.engine import Simulation

    scene = soft_scene()
    names = sorted(
        {effects.get(n).name for n in effects.names() if effects.get(n).kind in ("contact", "body")}
    )
    assert "air_drag" in names and "liquid_bridge" in names
    for n in names:
        scene.add_effect(n)
    scene.add_body(scene.add_template(sphere()), (0.0, 0.0, 0.006), "p")
    kernels = Simulation(scene).model.kernels
    assert all(k.module.name != m for k in kernels for m in ENGINE_MODULES), "not composed"
    for k, kernel in enumerate(kernels):
        _compile(kernel.module, tmp_path, f"composed{k}")
