"""A Duckiebot's five LEDs, as every backend takes them: the strict check of the
``robot.set_leds`` call (a person's input: anything wrong is an error and nothing changes) and
the lenient one of AIDO commands (an agent's stream: bad entries are dropped, values clamped)."""

from __future__ import annotations

import math
from typing import Any

# LEDPattern.rgb_vals order on a Duckiebot; AIDO's LEDSCommands uses the same names
LED_NAMES = ("front_left", "back_left", "center", "back_right", "front_right")
CHANNELS = ("r", "g", "b")
OFF = {"r": 0.0, "g": 0.0, "b": 0.0}
USAGE = (f"leds must map one or more LED names ({', '.join(LED_NAMES)}) to {{r, g, b}}, "
         "each a number from 0 to 1")


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def parse_call(params: Any) -> dict[str, dict[str, float]]:
    """The LEDs a ``robot.set_leds`` call sets, or ValueError naming the first problem."""
    leds = params.get("leds") if isinstance(params, dict) else None
    if not isinstance(leds, dict) or not leds:
        raise ValueError(USAGE)
    out = {}
    for name, colour in leds.items():
        if name not in LED_NAMES:
            raise ValueError(f"leds: no LED {name!r}; {USAGE}")
        if not isinstance(colour, dict) or set(colour) != set(CHANNELS):
            raise ValueError(f"leds.{name}: give exactly r, g and b, each from 0 to 1")
        for channel in CHANNELS:
            value = colour[channel]
            if not _number(value) or not 0 <= value <= 1:
                raise ValueError(f"leds.{name}.{channel}: {value!r} is not a number from 0 to 1")
        out[name] = {c: float(colour[c]) for c in CHANNELS}
    return out


def clean(leds: Any) -> dict[str, dict[str, float]]:
    """AIDO's LED commands: known names with numeric channels (missing ones 0), clamped to 0..1;
    anything else is dropped."""
    out = {}
    for name, colour in (leds.items() if isinstance(leds, dict) else ()):
        if name not in LED_NAMES or not isinstance(colour, dict):
            continue
        rgb = [colour.get(c, 0.0) for c in CHANNELS]
        if all(_number(v) for v in rgb):
            out[name] = {c: max(0.0, min(1.0, float(v))) for c, v in zip(CHANNELS, rgb)}
    return out


def full(leds: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """All five LEDs, the ones never set off."""
    return {name: dict(leds.get(name, OFF)) for name in LED_NAMES}
