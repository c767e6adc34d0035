"""Figures of a report as PNG files beside it (the plots characterise writes)."""
from __future__ import annotations

from pathlib import Path

from .._io import atomic_path

#: report figure key -> PNG name where it differs from ``<key>.png``
PNG_NAMES = {"rc": "resistance.png"}


def png_name(key: str) -> str:
    """File name of the PNG of report figure *key* (``pulses_25C_0`` -> ``pulses_25C.png``)."""
    if key in PNG_NAMES:
        return PNG_NAMES[key]
    if key.startswith("pulses_") and key.endswith("_0"):
        return key[:-2] + ".png"
    return f"{key}.png"


def write_pngs(images: dict[str, bytes | str], out_dir: str | Path, keys: list[str] | None = None) -> list[Path]:
    """Write the drawn figures (*images*: key -> PNG bytes) as PNG files; returns the paths."""
    out = Path(out_dir)
    paths = []
    for key, png in images.items():
        if isinstance(png, bytes) and (keys is None or key in keys):
            with atomic_path(out / png_name(key)) as tmp:
                tmp.write_bytes(png)
            paths.append(out / png_name(key))
    return paths
