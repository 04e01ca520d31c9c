"""Shared fixtures of the rrr3_model tests; also puts this folder on sys.path for the helper modules."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from model_cases import safe_poses, workspace_grid
from rrr3_model.params import RobotParams, paper_robot


@pytest.fixture(scope="session")
def robot() -> RobotParams:
    return paper_robot()


@pytest.fixture(scope="session")
def grid(robot: RobotParams) -> np.ndarray:
    """2 cm x-y grid at phi = -0.3, 0, 0.3 where the default mode reaches with both measures >= 0.05."""
    return workspace_grid(robot, step=0.02, phis=(-0.3, 0.0, 0.3), margin=0.05)


@pytest.fixture(scope="session")
def poses(robot: RobotParams) -> np.ndarray:
    """Twelve random poses well inside the singularity-free region (both measures >= 0.2)."""
    return safe_poses(robot, 12, np.random.default_rng(20240613), margin=0.2)
