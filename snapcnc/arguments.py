"""Argument types the commands share (argparse ``type=``: a bad value is said by name)."""
from __future__ import annotations

import argparse
import math


def speed_factor(text: str) -> float:
    """``max`` -> 0 (as fast as possible), else a positive factor of real time."""
    if text == "max":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be 'max' or a number, got {text!r}")
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"speed must be positive, got {text!r}")
    return value
