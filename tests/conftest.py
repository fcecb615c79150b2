"""Shared fixtures: the shipped hands, each built once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HANDS_DIR = ROOT / "configs" / "hands"
SHIPPED_HANDS = sorted(p.stem for p in HANDS_DIR.glob("*.yaml"))

# Rendering-capable libraries must never try to open a display in tests.
os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """name -> (HandSpec, BuildArtifacts) for every shipped hand, built on first use."""
    from handpipe.build import build
    from handpipe.resolve import load_hand

    cache: dict[str, tuple] = {}

    def get(name: str):
        if name not in cache:
            spec = load_hand(HANDS_DIR / f"{name}.yaml")
            cache[name] = (spec, build(spec, tmp_path_factory.mktemp(name) / "build"))
        return cache[name]

    return get
