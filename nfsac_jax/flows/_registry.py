"""kind name -> module (importing them registers each kind's pure functions with the base class)."""
from __future__ import annotations

from . import iaf, planar, radial

MODULES = {"radial": radial, "planar": planar, "iaf": iaf}
