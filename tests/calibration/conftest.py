import sys
from pathlib import Path

# the test-rig helpers (calib_rigs.py) import by name under --import-mode=importlib
sys.path.insert(0, str(Path(__file__).parent))
