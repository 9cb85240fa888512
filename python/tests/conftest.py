"""Shared fixtures: the `scenario` binary every result is compared with.

AUCMDP_SCENARIO_BIN names it (`cargo build -p scenario` builds
target/debug/scenario). The comparison is the point of these tests, so a
missing binary fails them rather than skipping them.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data"


class Cli:
    def __init__(self, binary: str):
        self.binary = binary

    def run(self, *args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [self.binary, *map(str, args)],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=600,
        )

    def json(self, *args: str):
        out = self.run(*args, "--json")
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)

    def error(self, *args: str) -> str:
        """The one-line message the command line prints after `error: `."""
        out = self.run(*args)
        assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
        line = out.stderr.strip().splitlines()[-1]
        assert line.startswith("error: "), out.stderr
        return line[len("error: ") :]


@pytest.fixture(scope="session")
def cli() -> Cli:
    binary = os.environ.get("AUCMDP_SCENARIO_BIN")
    if not binary:
        pytest.fail(
            "AUCMDP_SCENARIO_BIN is not set: build the command line "
            "(cargo build -p scenario) and point it at target/debug/scenario"
        )
    if not (os.path.isfile(binary) and os.access(binary, os.X_OK)):
        pytest.fail(f"AUCMDP_SCENARIO_BIN={binary} is not an executable file")
    return Cli(binary)


@pytest.fixture(autouse=True)
def _at_repo(monkeypatch):
    # Relative scenario paths read as the command line's, which runs at
    # the repository's root, so the error messages name the same path.
    monkeypatch.chdir(REPO)


def rel(path: Path) -> str:
    return os.path.relpath(path, REPO)
