"""Shared fixtures and the CI rule that nothing is skipped.

Optional dependencies (the ``train``, ``ray``, ``human`` and ``dev`` extras) are imported with
``pytest.importorskip`` where a test needs them, so the suite runs on a core install.  CI
installs every extra (``make test``), and there a skipped test is a failure: a skip would hide
a missing install step.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vibrobot_env import ENV_ID, VibroParams

#: The checkout's root (the folder of pyproject.toml); ``from conftest import ROOT``.
ROOT = Path(__file__).resolve().parents[1]
#: The paper's prototype, eq. (36) (frozen, so one instance serves every test).
PROTOTYPE = VibroParams.prototype()

_SKIPPED: list[str] = []


@pytest.fixture(scope="session")
def prototype() -> VibroParams:
    """The paper's prototype, eq. (36)."""
    return PROTOTYPE


@pytest.fixture(scope="session")
def env_id() -> str:
    """The current env id (VibroBot-v1)."""
    return ENV_ID


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``make test`` runs ``-n auto --dist loadgroup``) the tests that start
    a local Ray instance all run on one worker, one after the other, as in a serial run."""
    for item in items:
        if item.get_closest_marker("ray") is not None:
            item.add_marker(pytest.mark.xdist_group("ray"))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # An xfailed test ran and failed as its mark says; pytest reports it as skipped, with
    # ``wasxfail`` set.  Only a test that did not run counts.
    if report.skipped and not hasattr(report, "wasxfail") and os.environ.get("CI"):
        _SKIPPED.append(f"{report.nodeid}: {report.longrepr}")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _SKIPPED and exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if _SKIPPED:
        terminalreporter.write_line(
            f"CI: {len(_SKIPPED)} test(s) skipped, which CI does not allow:", red=True
        )
        for line in _SKIPPED:
            terminalreporter.write_line(f"  {line}", red=True)
