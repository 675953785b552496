"""The project as a user meets it: README commands, CI script, console script."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

from tests.conftest import REPO_ROOT


def _readme_commands() -> list[str]:
    text = (REPO_ROOT / "README.md").read_text()
    blocks = re.findall(r"## Set up.*?(?=\n## )", text, flags=re.S)
    assert blocks, "README.md has no 'Set up' section"
    return re.findall(r"```bash\n(.*?)\n```", blocks[0], flags=re.S)


def test_readme_gives_exactly_two_set_up_commands_and_ci_runs_the_test_one() -> None:
    commands = _readme_commands()
    assert len(commands) == 2
    assert all("\n" not in c for c in commands)
    main_job, test_job = commands
    assert "pip install ." in main_job and "twinscope" in main_job
    assert "pytest" in test_job
    ci = (REPO_ROOT / ".ci" / "run").read_text()
    at = 0
    for step in test_job.split(" && "):  # CI runs each step of the README's test command, in order (the linters between)
        found = ci.find(step, at)
        assert found >= 0, f".ci/run does not run {step!r} after the previous step"
        at = found + len(step)


def _twinscope() -> list[str]:
    exe = shutil.which("twinscope", path=str(REPO_ROOT / ".venv" / "bin")) or shutil.which("twinscope")
    return [exe] if exe else [sys.executable, "-m", "twinscope.app.cli"]


def test_bench_rdt_json_prints_the_issue_fields() -> None:
    out = subprocess.run([*_twinscope(), "bench", "rdt", "--json"], capture_output=True, text=True, timeout=120, check=True)
    figures = json.loads(out.stdout)
    for key in ("rcm_error_max_mm", "tcp_error_max_mm", "orientation_error_max_deg", "ik_tick_us_p50", "ik_tick_us_p99"):
        assert isinstance(figures[key], float)
    assert figures["rcm_error_max_mm"] <= 0.05


def test_unknown_benchmark_names_the_choices() -> None:
    out = subprocess.run([*_twinscope(), "bench", "everything"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "invalid choice: 'everything'" in out.stderr and "rdt" in out.stderr


def test_demo_runs_headless() -> None:
    out = subprocess.run([*_twinscope(), "demo", "--seconds", "1"], capture_output=True, text=True, timeout=60, check=True)
    assert "worst RCM error" in out.stdout
