"""Whether ecospy (the Ecos master) can run here: it needs Debian's libtbb12, which a fresh machine
lacks until ``.ci/run`` (or the user) installs it. Shared by the tests that drive Ecos."""

from __future__ import annotations

import ctypes


def ecos_unavailable() -> str | None:
    """None if ecospy imports and its libtbb.so.12 loads, else the skip reason."""
    try:
        ctypes.CDLL("libtbb.so.12")
    except OSError:
        return "libtbb.so.12 is absent (Debian: apt-get install libtbb12): ecospy cannot load"
    try:
        import ecospy  # noqa: F401
    except Exception as exc:  # noqa: BLE001 -- any import failure is a skip reason
        return f"ecospy does not import: {exc}"
    return None
