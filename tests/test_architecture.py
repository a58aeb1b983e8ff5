"""The dependency direction of DESIGN.md, tested: each package imports with the
packages it must not need blocked."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

BLOCKER = textwrap.dedent("""
    import importlib.abc, sys
    class Block(importlib.abc.MetaPathFinder):
        def __init__(self, names): self.names = names
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in self.names:
                raise ImportError(f"{{name}} is blocked for this package")
    sys.meta_path.insert(0, Block({blocked!r}))
    import importlib, pkgutil
    pkg = importlib.import_module({package!r})
    for info in pkgutil.walk_packages(pkg.__path__, {package!r} + "."):
        if info.name.split(".")[-1] in {exempt!r}:
            continue
        importlib.import_module(info.name)
""")


@pytest.mark.parametrize(
    "package, blocked, exempt",
    [
        # the controller is hardware-agnostic: numpy/scipy only
        ("controller", {"irtrack", "synthetic_data", "calibration", "cv2", "rerun"}, set()),
        # calibration uses irtrack's types; synthetic data only in the --demo path
        ("calibration", {"synthetic_data", "controller", "aniposelib"}, {"demo", "cli"}),
        # the vision pipeline never needs the simulator, except the closed-loop runner
        ("irtrack", {"synthetic_data", "calibration", "aniposelib"},
         {"loop", "experiments", "run", "vision_sensor", "closed_loop"}),
    ],
)
def test_package_imports_without_forbidden_dependencies(package, blocked, exempt):
    code = BLOCKER.format(blocked=sorted(blocked), package=package, exempt=sorted(exempt))
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
