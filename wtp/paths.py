"""Where the project's data folders are (robots/, tools/, programs/ at the repository top)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROBOTS_DIR = ROOT / "robots"
TOOLS_DIR = ROOT / "tools"
PROGRAMS_DIR = ROOT / "programs"
LWR_DIR = ROBOTS_DIR / "lwr4plus"
