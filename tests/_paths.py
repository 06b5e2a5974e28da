"""Where the shared real scenes are: ../shared beside the checkout (as CI lays it out), found
relative to the repository so that every clone finds its own."""

import pathlib

_REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = _REPO.parent / "shared"
MIDDLEBURY_V2 = SHARED / "data" / "middlebury-v2"
