"""Where the shipped data folders are: robots/, tools/, programs/.

In a source checkout (an editable install) they are the repository's top-level folders; a
wheel maps the same folders into the package as `wtp/shipped/` (pyproject.toml), so an
installed wtp finds them from any working folder. A user's own files are resolved from the
working folder or an absolute path (`wtp.config.resolve_named_file`), never from here.
"""

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_INSTALLED = _PACKAGE / "shipped"
ROOT = _INSTALLED if (_INSTALLED / "robots").is_dir() else _PACKAGE.parent
ROBOTS_DIR = ROOT / "robots"
TOOLS_DIR = ROOT / "tools"
PROGRAMS_DIR = ROOT / "programs"
NOT_PROGRAMS = {"studies": "a study: run it with `wtp sweep`"}
"""Folders of programs/ that hold something else than teach programs (left out of the program names)."""
LWR_DIR = ROBOTS_DIR / "lwr4plus"
