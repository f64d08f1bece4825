"""The RC model's calibration to EnergyPlus (issue 12, section 2), the comfort rule and the controllers'
dependencies."""

from __future__ import annotations

import subprocess
import sys


def test_controllers_import_neither_sb3_offline_nor_torch():
    code = (
        "import sys; import hvac_gym.controllers; "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sb3_offline', 'torch', 'stable_baselines3')); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
