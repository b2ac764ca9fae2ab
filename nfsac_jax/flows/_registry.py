"""kind name -> module; PURE[kind] = (forward, inverse)."""
from __future__ import annotations

from . import iaf, planar, radial

MODULES = {"radial": radial, "planar": planar, "iaf": iaf}
PURE = {name: (mod.forward, mod.inverse) for name, mod in MODULES.items()}
