from __future__ import annotations

from pathlib import Path

import pytest

from raist.sim.config import SimConfig
from raist.sim.netinfo import NetInfo
from raist.sim.network import NetworkSpec, build_network
from raist.sim.traffic import types_file


@pytest.fixture(scope="session")
def net_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("networks")


@pytest.fixture(scope="session")
def small_net(net_dir: Path) -> NetInfo:
    return NetInfo.load(build_network(NetworkSpec("grid_small", 0), net_dir))


@pytest.fixture(scope="session")
def types(net_dir: Path) -> str:
    return str(types_file(net_dir))


@pytest.fixture()
def empty_cfg() -> SimConfig:
    """No background traffic: only the ego and the template's protagonists."""
    return SimConfig(background_vehicles=0, background_persons=0)
