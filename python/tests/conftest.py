"""Fixtures of the package's tests. They run through `cargo test`
(tests/tests/python_package.rs), which builds the extension, starts a server and sets the
AVIARY_TEST_* variables; a missing variable fails the test, naming that entry point."""

import os
from pathlib import Path

import pytest


def _env(name: str) -> str:
    value = os.environ.get(name)
    if not value:
        pytest.fail(f"{name} is not set: run these tests with ./test (or cargo test --workspace)")
    return value


@pytest.fixture(scope="session")
def server_url() -> str:
    return _env("AVIARY_TEST_SERVER")


@pytest.fixture(scope="session")
def server_token() -> str:
    return _env("AVIARY_TEST_TOKEN")


@pytest.fixture(scope="session")
def repo() -> Path:
    return Path(_env("AVIARY_REPO"))


@pytest.fixture()
def scratch(tmp_path: Path) -> Path:
    return tmp_path
