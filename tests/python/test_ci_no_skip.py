"""The CI check on skips: with ``CI=true`` a run with a skipped test fails; without, it passes."""

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent


def _run(tmp_path, ci):
    (tmp_path / "test_probe.py").write_text("import pytest\n\ndef test_ok():\n    pass\n\ndef test_skipped():\n    pytest.skip('no package')\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    if ci:
        env["CI"] = "true"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "ci_no_skip", "-p", "no:cacheprovider", str(tmp_path / "test_probe.py")],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)


def test_a_skip_fails_the_run_in_ci(tmp_path):
    r = _run(tmp_path, ci=True)
    assert r.returncode != 0 and "skipped in CI" in r.stdout, r.stdout + r.stderr


def test_a_skip_is_a_skip_outside_ci(tmp_path):
    r = _run(tmp_path, ci=False)
    assert r.returncode == 0 and "1 skipped" in r.stdout, r.stdout + r.stderr
