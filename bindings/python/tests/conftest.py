import sys
from pathlib import Path

# Import the package from this checkout (bindings/python/rsmt) without installing it.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
