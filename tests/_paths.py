"""Where the shared real scenes are: ../shared beside the checkout (as CI lays it out)."""

import pathlib

_REPO = pathlib.Path(__file__).resolve().parents[1]
_CANDIDATES = [_REPO.parent / "shared", pathlib.Path("/work/shared")]
SHARED = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])
MIDDLEBURY_V2 = SHARED / "data" / "middlebury-v2"
