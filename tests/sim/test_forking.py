"""Failures in a forked child: a failed scene is retried, a code error is raised at once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import raist.sim.worker as worker_module
from raist.sim.config import SimConfig
from raist.sim.forking import ForkError, fork_call
from raist.sim.worker import Worker


def _raise(exc: BaseException) -> Any:
    raise exc


@pytest.mark.parametrize(("exc", "code_error"), [
    (ValueError("no lane"), False), (RuntimeError("TraCI"), False), (KeyError("veh"), False),
    (TypeError("bad call"), True), (NameError("name 'x'"), True), (AttributeError("a"), True),
])
def test_a_fork_error_says_whether_the_child_raised_a_code_error(exc, code_error) -> None:
    with pytest.raises(ForkError) as info:
        fork_call(lambda: _raise(exc))
    assert info.value.code_error is code_error
    assert type(exc).__name__ in str(info.value)


@pytest.mark.parametrize(("exc", "code_error"), [(ValueError("v"), False), (TypeError("t"), True)])
def test_a_code_error_in_a_nested_fork_stays_a_code_error(exc, code_error) -> None:
    with pytest.raises(ForkError) as info:
        fork_call(lambda: fork_call(lambda: _raise(exc)))
    assert info.value.code_error is code_error


def test_fork_call_returns_the_childs_value() -> None:
    assert fork_call(lambda: {"a": [1, 2]}) == {"a": [1, 2]}


def _failing_episode(exc: BaseException) -> Any:
    def run_episode(*args: Any, **kwargs: Any) -> Any:
        raise exc
    return run_episode


def test_the_worker_raises_a_code_error_at_once_and_retries_a_failed_scene(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = SimConfig(out=str(tmp_path), background_vehicles=0, background_persons=0,
                    max_attempts=2, families=("grid_small",))
    worker = Worker(cfg)
    try:
        monkeypatch.setattr(worker_module, "run_episode",
                            _failing_episode(NameError("name 'lane' is not defined")))
        with pytest.raises(RuntimeError, match=r"raised a code error.*NameError") as info:
            worker.simulate(0)
        assert "every attempt failed" not in str(info.value)
        monkeypatch.setattr(worker_module, "run_episode",
                            _failing_episode(ValueError("no room on the lane")))
        with pytest.raises(RuntimeError, match="every attempt failed.*no room on the lane"):
            worker.simulate(0)
    finally:
        worker.close()
