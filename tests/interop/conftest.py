"""Shared fixtures for the interop tests: the `orchard` binary and optional public data."""
import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def orchard_bin() -> pathlib.Path:
    path = pathlib.Path(os.environ.get("ORCHARD_BIN", REPO / "target" / "debug" / "orchard"))
    if not path.exists():
        raise RuntimeError(f"orchard binary not found at {path}; build it with `cargo build -p orchard-cli`")
    return path


@pytest.fixture(scope="session")
def shared_data():
    """Path to the public benchmark data folder (../shared/data) or None when absent."""
    env = os.environ.get("ORCHARD_SHARED_DATA")
    path = pathlib.Path(env) if env else REPO.parent / "shared" / "data"
    return path if path.is_dir() else None


def run_orchard(bin_path, *args, check=True):
    """Runs the orchard binary and returns the CompletedProcess (text mode)."""
    return subprocess.run([str(bin_path), *map(str, args)], capture_output=True, text=True, check=check)
