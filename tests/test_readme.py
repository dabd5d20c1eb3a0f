"""The README's minimal example runs as written (a doctest of its first python block)."""

import os
import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _first_python_block() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Minimal example", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "README's Minimal example has no python block"
    return match.group(1)


def test_readme_minimal_example_runs(tmp_path):
    code = _first_python_block()
    assert 'robosuite.make("PegInHoleMultiShape"' in code and "gymnasium.make" in code
    # Run as a user would, from outside the repository, and check what it built.
    check = ("\nimport numpy as np\n"
             "assert obs['peg_pose'].shape == (6,) and np.isfinite(obs['ft']).all()\n"
             "assert info['outcome'] in ('failure', 'contact', 'inserted', 'success')\n"
             "assert genv.observation_space['peg_pose'].dtype == np.float32\n"
             "print('README-OK')\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOSUITE_PEG_")}
    proc = subprocess.run([sys.executable, "-c", code + check], cwd=tmp_path, capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[-1] == "README-OK" and any(o in proc.stdout for o in ("failure", "contact", "inserted", "success"))
