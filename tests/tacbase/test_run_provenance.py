"""run_provenance: the commit and numeric stack a measured report states."""

import re
import subprocess
from pathlib import Path

from tacbase.run_provenance import SNAPSHOT_FILE, run_provenance

ROOT = Path(__file__).resolve().parents[2]


def test_a_checkout_names_its_commit_and_stack():
    env = run_provenance(ROOT)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert env["git_head"] == head and re.fullmatch(r"[0-9a-f]{40}", head)
    assert env["run_in_snapshot"] is False
    assert env["torch"] and env["numpy"] and env["torch_cpu_capability"]


def test_a_snapshot_outside_git_names_the_commit_it_was_made_from(tmp_path):
    (tmp_path / SNAPSHOT_FILE).write_text("ab" * 20 + "\n")
    env = run_provenance(tmp_path)
    assert env["git_head"] == "ab" * 20 and env["run_in_snapshot"] is True
    assert env["uncommitted_recipe_or_generator_files"] == []
