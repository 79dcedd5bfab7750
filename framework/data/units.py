"""Lengths in the units motion-capture files state, to metres."""

from __future__ import annotations

#: A file's length unit (lower case, spaces removed) to metres.
UNITS_TO_METRES: dict[str, float] = {
    "mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3,
    "millimetres": 1e-3,
    "cm": 1e-2, "centimeter": 1e-2, "centimeters": 1e-2, "centimetre": 1e-2,
    "centimetres": 1e-2,
    "dm": 0.1,
    "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
}


def metres_per(units: str) -> float | None:
    """Metres per ``units`` (``"mm"``, ``"Millimeters"``, ...); None if unknown."""
    return UNITS_TO_METRES.get(units.strip().lower().replace(" ", ""))
