"""Binary formats read through well-kept optional libraries (extra
``cyclerkit[binary]``): never hand-written binary decoding."""
from __future__ import annotations

from pathlib import Path

from ..errors import ParseError

_NEEDS = {
    "arbin_res": ("galvani", "Arbin .res (MS Access) files need 'pip install cyclerkit[binary]' (galvani) and the "
                  "mdbtools program; or export CSV/XLSX from MITS Pro"),
    "biologic_mpr": ("galvani", "BioLogic .mpr files need 'pip install cyclerkit[binary]' (galvani); or export "
                     ".mpt text from EC-Lab"),
    "neware_ndax": ("fastnda", "Neware .nda/.ndax files need 'pip install cyclerkit[binary]' (fastnda); or export "
                    "CSV/XLSX from BTSDA"),
}


def read_optional(path: Path, kind: str, *, tz: str = "UTC"):
    module, hint = _NEEDS.get(kind, (None, f"format {kind!r} is not readable"))
    if module is None:
        raise ParseError(str(path), hint)
    try:
        __import__(module)
    except ImportError:
        raise ParseError(str(path), f"detected {kind}: {hint}") from None
    raise ParseError(str(path), f"detected {kind}: reading through {module} is not wired up yet; {hint}")
