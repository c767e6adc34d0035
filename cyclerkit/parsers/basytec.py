"""basytec exports (layouts being written)."""
from __future__ import annotations

LAYOUTS = ()
