"""Shared fixtures and paths: the objects the tests grasp, loaded once per session."""

import os
import warnings

import pytest

import jaxgrasp as jg

# The repository's meshes (sources and licences in data/README.md), never a path outside it.
MESHES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "meshes")
ORIGINAL_KNIGHT = os.path.join(MESHES, "knight", "staunton_knight_original.stl")
YCB = {
    name: os.path.join(MESHES, "ycb", name, "textured.obj")
    for name in ("003_cracker_box", "011_banana", "025_mug", "035_power_drill")
}


@pytest.fixture(scope="session")
def knight():
    """The built-in 4750-triangle knight (watertight: torques about its centre of mass)."""
    return jg.load_object("knight")


@pytest.fixture(scope="session")
def box():
    """The built-in 1628-triangle box of the paper's Example 1."""
    return jg.load_object("box")


@pytest.fixture(scope="session")
def banana():
    """A real YCB scan, 16384 triangles, watertight once its UV seams are merged."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", jg.CenterWarning)
        return jg.load_object(YCB["011_banana"])
